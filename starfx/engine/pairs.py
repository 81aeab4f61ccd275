"""Finding stereo pairs in the folders and files a user names.

A pair is ``NAME_L.ext`` + ``NAME_R.ext`` (also ``_left``/``_right``, ``_base``/``_match``, any
case), or a folder holding exactly two images (sorted by name, the first is the base).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from starfx.errors import ConfigError

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".tif", ".tiff", ".exr", ".bmp", ".webp", ".hdr"}
_SIDE = re.compile(r"^(?P<name>.+?)[_-](?P<side>l|r|left|right|base|match)$", re.IGNORECASE)
_BASE_SIDES = {"l", "left", "base"}

RESERVED_NAMES = ("run", "compare")  # OUT/run.json, OUT/compare.json and .html
RUN_SUMMARY = "run.json"  # what a run writes into OUT; a folder holding it is never an input


@dataclass(frozen=True)
class Pair:
    name: str
    base: Path
    match: Path


@dataclass(frozen=True)
class Discovery:
    pairs: list[Pair]
    unpaired: dict[Path, str]  # image -> why it pairs with nothing (it is said and skipped)
    unreadable: list[str]  # "FOLDER: cannot read (why)" for folders that cannot be listed


def is_image(path: Path) -> bool:
    return (
        path.is_file() and path.suffix.lower() in IMAGE_SUFFIXES and not path.name.startswith(".")
    )


def discover_pairs(inputs: list[Path]) -> Discovery:
    """Pairs from folders and files; a missing path or an input with no pair is a ConfigError."""
    loose_images: list[Path] = []
    pairs: list[Pair] = []
    seen: set[Path] = set()
    unreadable: list[str] = []
    for given in inputs:
        path = Path(given)
        if path.absolute() in seen:
            continue  # the same folder or file named twice
        seen.add(path.absolute())
        if not path.exists():
            raise ConfigError(f"{path}: no such file or folder")
        if path.is_file():
            if not is_image(path):
                raise ConfigError(
                    f"{path}: not an image file ({', '.join(sorted(IMAGE_SUFFIXES))})"
                )
            loose_images.append(path)
            continue
        children = _listing(path, unreadable)
        loose_images.extend(child for child in children if is_image(child))
        for folder in (child for child in children if _input_folder(child, unreadable)):
            folder_images = [child for child in _listing(folder, unreadable) if is_image(child)]
            if len(folder_images) == 2 and not _by_suffix(folder_images)[0]:
                pairs.append(Pair(folder.name, folder_images[0], folder_images[1]))
            else:
                loose_images.extend(folder_images)
    loose_images = list({image.absolute(): image for image in loose_images}.values())
    suffix_pairs, unpaired = _by_suffix(loose_images)
    pairs.extend(suffix_pairs)
    names = [pair.name for pair in pairs]
    clashes = sorted({name for name in names if names.count(name) > 1})
    if clashes:
        raise ConfigError(
            f"two pairs share the name {clashes[0]!r}: rename one, outputs would collide"
        )
    for pair in pairs:
        if pair.name.lower() in RESERVED_NAMES or pair.name.lower().endswith(".sheet"):
            raise ConfigError(
                f"{pair.base}: a pair named {pair.name!r} would overwrite the run's own files"
                f" in OUT (run.json, compare.*, NAME.sheet.png): rename its images"
            )
    if not pairs:
        if unreadable:
            raise ConfigError(unreadable[0])
        shown = ", ".join(str(p) for p in inputs)
        raise ConfigError(f"{shown}: no stereo pairs found (expected NAME_L/NAME_R images)")
    pairs.sort(key=lambda pair: pair.name)
    return Discovery(pairs, dict(sorted(unpaired.items())), unreadable)


def _listing(folder: Path, unreadable: list[str]) -> list[Path]:
    """The folder's entries, sorted; none, with the reason noted, when it cannot be listed."""
    try:
        return sorted(folder.iterdir())
    except OSError as error:
        unreadable.append(f"{folder}: cannot read ({error.strerror})")
        return []


def _input_folder(path: Path, unreadable: list[str]) -> bool:
    """A subfolder that may hold a pair: not one that starfx wrote (its run summary marks it)."""
    try:
        return path.is_dir() and not (path / RUN_SUMMARY).is_file()
    except OSError as error:  # a folder that cannot be searched
        unreadable.append(f"{path}: cannot read ({error.strerror})")
        return False


def _by_suffix(images: list[Path]) -> tuple[list[Pair], dict[Path, str]]:
    """Pairs by their names' side suffixes; the images left over, each with the reason."""
    sides: dict[tuple[Path, str], dict[bool, list[Path]]] = {}
    unpaired: dict[Path, str] = {}
    for image in images:
        match = _SIDE.match(image.stem)
        if match is None:
            unpaired[image] = "its name has no side (NAME_L / NAME_R)"
            continue
        group = sides.setdefault((image.parent, match["name"]), {True: [], False: []})
        group[match["side"].lower() in _BASE_SIDES].append(image)
    pairs = []
    for (_, name), group in sides.items():
        bases, matches = group[True], group[False]
        if len(bases) == 1 and len(matches) == 1:
            pairs.append(Pair(name, bases[0], matches[0]))
            continue
        reason = _unpaired_reason(name, bases, matches)
        unpaired.update((image, reason) for image in bases + matches)
    return pairs, unpaired


def _unpaired_reason(name: str, bases: list[Path], matches: list[Path]) -> str:
    for side, images in (("base", bases), ("match", matches)):
        if len(images) > 1:
            shown = ", ".join(image.name for image in images)
            return (
                f"{len(images)} images claim to be the {side} of pair {name!r} ({shown}); keep one"
            )
    return f"pair {name!r} has no {'match' if bases else 'base'} image"
