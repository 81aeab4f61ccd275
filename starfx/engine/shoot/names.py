"""The names of the files starfx writes for a pair, and the paths a shoot's own files may name.

A pair's name becomes file names: ``OUT/NAME.<ext>``, ``OUT/NAME.json``, ``OUT/NAME.sheet.png``
and ``OUT/starfx-overrides/NAME.yaml``. So it must be one file name, the same on every
disk: not a path (no ``/``, not ``.`` or ``..``), not hidden (starfx's temporaries start with a
dot), no control characters (a NUL, a newline) nor bidirectional ones (which show it
reordered), UTF-8 text, and short enough that ``NAME.sheet.png`` fits in a file name's 255
bytes. ``name_problem`` says what is wrong with
a name; pair discovery refuses such a pair before any work, naming its file.

``--name`` gives the result image another name, from the pair's name and its base photo's
stem (``result_name``); the same rules hold for it (``planning.PairFiles.result_names``).

A file of the shoot (``pairs.csv``) names images in its folder: ``shoot_path_problem`` refuses
an absolute path or one that climbs out with ``..``.
"""

from __future__ import annotations

import string
import unicodedata
from pathlib import PurePath

FILE_NAME_BYTES = 255  # the most a file name holds on Linux, macOS and Windows file systems
LONGEST_SUFFIX = ".sheet.png"  # of the files named after a pair
MAX_NAME_BYTES = FILE_NAME_BYTES - len(LONGEST_SUFFIX)  # 245
# --name: the fields of a result's name, the pair's name and its base photo's file stem.
RESULT_NAME_FIELDS = ("name", "stem")
DEFAULT_RESULT_NAME = "{name}"  # OUT/NAME.<ext>
OVERRIDES_FOLDER = "starfx-overrides"  # OUT/starfx-overrides/NAME.yaml: tune saves them there
_BIDI_CONTROLS = {"LRE", "RLE", "LRO", "RLO", "PDF", "LRI", "RLI", "FSI", "PDI"}


def name_problem(name: str, longest_suffix: str = LONGEST_SUFFIX) -> str | None:
    """What keeps ``name`` from naming a pair's files (the longest ending in
    ``longest_suffix``), or None when it can."""
    if not name:
        return "is empty"
    if name in (".", ".."):
        return f"is {name!r}: a pair's name is one file name in OUT, not a folder"
    if "/" in name:
        return "holds a '/': a pair's name is one file name in OUT, not a path"
    if name.startswith("."):
        return "starts with a dot: its files would be hidden"
    if any(unicodedata.category(character) == "Cc" for character in name):
        return "holds a control character (a NUL byte, a newline, a tab)"
    if any(unicodedata.bidirectional(character) in _BIDI_CONTROLS for character in name):
        return "holds a bidirectional control character: it would show reordered"
    try:
        size = len(name.encode("utf-8"))
    except UnicodeEncodeError:
        return "is not UTF-8 text (a file name from another system's encoding): rename it"
    most = FILE_NAME_BYTES - len(longest_suffix.encode("utf-8"))
    if size > most:
        return (
            f"is {size} bytes long: at most {most}, for NAME{longest_suffix} to fit"
            f" in a file name's {FILE_NAME_BYTES} bytes"
        )
    return None


def result_name_problem(pattern: str) -> str | None:
    """What is wrong with ``pattern`` (``--name``) as a result's name before any pair fills it
    in, or None: a field other than ``RESULT_NAME_FIELDS``, a format spec, a ``/``."""
    if not pattern:
        return "is empty"
    try:
        parts = list(string.Formatter().parse(pattern))
    except ValueError as error:
        return f"is not a pattern ({error}; a literal brace is written {{{{ or }}}})"
    for literal, field, spec, conversion in parts:
        if "/" in literal:
            return "holds a '/': it names one file in OUT, not a path"
        if field is None:
            continue
        if field not in RESULT_NAME_FIELDS:
            known = ", ".join(f"{{{known}}}" for known in RESULT_NAME_FIELDS)
            return f"has the field {{{field}}}: the fields are {known}"
        if spec or conversion:
            return f"formats the field {{{field}}}: give it plain, as {{{field}}}"
    return None


def result_name(pattern: str, name: str, stem: str) -> str:
    """A result's file name before its suffix: ``pattern`` (``result_name_problem`` found
    nothing wrong with it) with the pair's ``name`` and its base photo's ``stem``."""
    return pattern.format(name=name, stem=stem)


def shoot_path_problem(text: str) -> str | None:
    """What keeps ``text``, a path a shoot's file gives, from naming a file inside the shoot's
    folder, or None when it does."""
    if any(unicodedata.category(character) == "Cc" for character in text):
        return "holds a control character (a NUL byte, a newline, a tab)"
    path = PurePath(text)
    if path.is_absolute() or text.startswith("~"):
        return "is not inside the folder: give a path relative to it"
    if ".." in path.parts:
        return "climbs out of the folder ('..'): give a path inside it"
    return None
