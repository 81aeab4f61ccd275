"""Finding stereo pairs in the folders and files a user names.

A pair is ``NAME_L.ext`` + ``NAME_R.ext`` (also ``_left``/``_right``, ``_base``/``_match``, any
case), or a subfolder holding exactly two images (sorted by name, the first is the base) of one
size and orientation that their capture times do not put minutes apart, or two images a
folder's ``pairs.csv`` or their capture times pair (``starfx.engine.shoot.pairing``). The folder
named itself is a shoot, not a pair: two loose images there, without those names, a
``pairs.csv`` or capture times, are two lone shots (as likely unrelated photos as one scene).
Subfolders are searched at any depth (a camera card's ``DCIM/100CANON/``), but not hidden ones
nor those starfx wrote.

A shot a camera saved in two formats (``IMG_0412.CR2`` beside ``IMG_0412.JPG``: one stem in one
folder) is one image: the one the folder's ``pairs.csv`` lists, else the rendered one, not the
RAW (of two rendered ones, the first by name), runs; the other is skipped, saying which runs.

An image that pairs with nothing is a lone shot: a ``Pair`` whose match is its base, named by
its stem, its reason saying why it paired with nothing. It runs without depth (self-calibration
finds no baseline between an image and itself, and the stages fall back to sizing stars from
each light's own evidence).
"""

from __future__ import annotations

import re
import unicodedata
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from starfx.engine.imaging.heif import HEIF_SUFFIXES
from starfx.engine.imaging.imageio import openimageio_suffixes
from starfx.engine.imaging.raw import RAW_SUFFIXES, is_raw
from starfx.engine.shoot.names import OVERRIDES_FOLDER, name_problem
from starfx.engine.shoot.pairing import (
    PAIRING_FILE,
    Paired,
    not_one_scene,
    pair_by_capture,
    pairs_from_file,
)
from starfx.errors import ConfigError

# Every suffix OpenImageIO reads, HEIC / HEIF and camera RAW.
IMAGE_SUFFIXES = openimageio_suffixes("input_format_list") | HEIF_SUFFIXES | RAW_SUFFIXES
_NO_SIDE = "its name has no side (NAME_L / NAME_R)"
_ALONE = ("the only image named", "the only image in its folder")  # a group of one
_SIDE = re.compile(r"^(?P<name>.+?)[_-](?P<side>l|r|left|right|base|match)$", re.IGNORECASE)
_BASE_SIDES = {"l", "left", "base"}
_SIDE_FOLDERS = (("left", "right"), ("base", "match"), ("l", "r"))  # a stereo dataset's cameras

RESERVED_NAMES = ("run", "compare")  # OUT/run.json, OUT/compare.json and .html
RUN_SUMMARY = "run.json"  # what a run writes into OUT; a folder holding it is never an input
COMPARISON = "compare.json"  # what a comparison writes into its OUT: nor is a folder holding it
LONE_SHOT = "lone shot"  # how a lone shot's reason starts: "lone shot: WHY"


@dataclass(frozen=True)
class Pair:
    name: str
    base: Path
    match: Path  # the base itself for a lone shot
    reason: str = "names: _L / _R"  # or a folder of two, pairs.csv, capture time

    @property
    def lone(self) -> bool:
        """A lone shot: one photo, its own match; it runs without depth."""
        return self.base == self.match

    @property
    def lone_warning(self) -> str | None:
        """What a lone shot's manifest warns of (None for a pair)."""
        if not self.lone:
            return None
        why = self.reason.removeprefix(f"{LONE_SHOT}: ")
        return (
            f"a lone shot (no match image: {why}): stars sized from each light's own evidence,"
            " without depth"
        )


def lone_shot(image: Path, why: str) -> Pair:
    """The lone shot of an image that paired with nothing (``why``), named by its stem."""
    return Pair(image.stem, image, image, f"{LONE_SHOT}: {why}")


@dataclass(frozen=True)
class Discovery:
    pairs: list[Pair]  # the lone shots among them (``Pair.lone``) unless they were skipped
    # image -> why it does not run: it pairs with nothing and lone shots are skipped, or it is
    # another format of a shot that runs
    unpaired: dict[Path, str]
    unreadable: list[str]  # "FOLDER: cannot read (why)" for folders that cannot be listed


def is_image(path: Path) -> bool:
    return (
        path.is_file() and path.suffix.lower() in IMAGE_SUFFIXES and not path.name.startswith(".")
    )


def discover_pairs(inputs: list[Path], lone_shots: bool = True) -> Discovery:
    """Pairs from folders and files, and each image that pairs with nothing as a lone shot
    (``lone_shot``), or with ``lone_shots`` False skipped, with why; a missing path, inputs
    without an image to run or names that would collide are a ConfigError.

    The images named directly are one group, each folder's and subfolder's another. In a group,
    names pair first (``NAME_L`` / ``NAME_R``); a subfolder of exactly two images is a pair
    (unless their headers say otherwise: ``pairing.not_one_scene``); a
    folder's ``pairs.csv``, or else capture times, pair images whose names say nothing
    (``starfx.engine.shoot.pairing``; one without a capture time pairs no other way). Subfolders
    ``left/`` and ``right/`` (or ``base/`` and ``match/``) pair their images of the same name.
    """
    given: list[Path] = []
    pairs: list[Pair] = []
    unpaired: dict[Path, str] = {}
    other_formats: dict[Path, str] = {}  # image -> the shot it is another format of
    seen: set[Path] = set()
    in_folders: set[Path] = set()  # the images of the folders named: a group of their own
    unreadable: list[str] = []
    for entry in inputs:
        path = Path(entry)
        if path.absolute() in seen:
            continue  # the same folder or file named twice
        seen.add(path.absolute())
        if not path.exists():
            raise ConfigError(f"{path}: no such file or folder")
        if path.is_file():
            if not is_image(path):
                raise ConfigError(f"{path}: not an image file OpenImageIO reads")
            given.append(path)
            continue
        _folder(path, pairs, unpaired, unreadable, in_folders, other_formats, set())
    given = [image for image in given if image.absolute() not in in_folders]
    group_pairs, group_unpaired = _group(given, None, other_formats)
    pairs += group_pairs
    unpaired.update(group_unpaired)
    pairs = list({(pair.base.absolute(), pair.match.absolute()): pair for pair in pairs}.values())
    paired = {image.absolute() for pair in pairs for image in (pair.base, pair.match)}
    unpaired = {image: why for image, why in unpaired.items() if image.absolute() not in paired}
    if lone_shots:
        pairs += [lone_shot(image, why) for image, why in unpaired.items()]
        unpaired = {}
    unpaired.update((i, why) for i, why in other_formats.items() if i.absolute() not in paired)
    _check_names(pairs)
    if not pairs:
        if unreadable:
            raise ConfigError(unreadable[0])
        shown = ", ".join(str(p) for p in inputs)
        if lone_shots:
            raise ConfigError(f"{shown}: no images found (of the formats OpenImageIO reads)")
        first = min(unpaired.items(), default=None)
        why = f"; {first[0].name}: {first[1]}" if first else ""
        raise ConfigError(
            f"{shown}: no stereo pairs found (NAME_L/NAME_R images, shots a moment apart, or"
            f" a {PAIRING_FILE}){why}"
        )
    pairs.sort(key=lambda pair: pair.name)
    return Discovery(pairs, dict(sorted(unpaired.items())), unreadable)


def _folder(
    folder: Path,
    pairs: list[Pair],
    unpaired: dict[Path, str],
    unreadable: list[str],
    in_folders: set[Path],
    other_formats: dict[Path, str],
    searched: set[Path],
    subfolder: bool = False,
) -> None:
    """The pairs of a folder's own images (of a ``subfolder``'s two, their pair), of its side
    folders (``_side_folders``) and, in turn, of each of its other subfolders at any depth (a
    camera card's ``DCIM/100CANON/``), each folder once however links lead back to it
    (``searched``)."""
    try:
        real = folder.resolve()
    except (OSError, RuntimeError):  # a link loop: nothing to search there
        return
    if real in searched:
        return
    searched.add(real)
    children = _listing(folder, unreadable)
    images = [child for child in children if is_image(child)]
    in_folders.update(image.absolute() for image in images)
    group_pairs, group_unpaired = _group(images, folder, other_formats, subfolder)
    pairs += group_pairs
    unpaired.update(group_unpaired)
    sides = _side_folders(children)
    if sides is not None:
        side_pairs, side_unpaired = _side_folder_pairs(
            *sides, unreadable, in_folders, other_formats
        )
        pairs += side_pairs
        unpaired.update(side_unpaired)
    for sub in children:
        if sides is not None and sub in sides or not _input_folder(sub, unreadable):
            continue
        _folder(sub, pairs, unpaired, unreadable, in_folders, other_formats, searched, True)


def _side_folders(children: list[Path]) -> tuple[Path, Path] | None:
    """The base and match folders among ``children``: one folder named for each side (``left``
    and ``right``, ``base`` and ``match``, ``l`` and ``r``, in any case), as stereo datasets
    keep their two cameras; None when there are not exactly one of each."""
    folders = [child for child in children if child.is_dir()]
    for base_name, match_name in _SIDE_FOLDERS:
        bases = [f for f in folders if f.name.lower() == base_name]
        matches = [f for f in folders if f.name.lower() == match_name]
        if len(bases) == 1 and len(matches) == 1:
            return bases[0], matches[0]
    return None


def _side_folder_pairs(
    base_folder: Path,
    match_folder: Path,
    unreadable: list[str],
    in_folders: set[Path],
    other_formats: dict[Path, str],
) -> tuple[list[Pair], dict[Path, str]]:
    """``BASE/NAME.ext`` with ``MATCH/NAME.ext`` (any image suffix each), named NAME."""
    reason = f"folders {base_folder.name}/ and {match_folder.name}/"
    found = {}
    for folder in (base_folder, match_folder):
        found[folder] = {}
        images = list(filter(is_image, _listing(folder, unreadable)))
        in_folders.update(image.absolute() for image in images)
        for image in _one_format_each(images, other_formats):
            found[folder].setdefault(image.stem, []).append(image)
    pairs, unpaired = [], {}
    for name, bases in found[base_folder].items():
        matches = found[match_folder].get(name, [])
        if len(bases) == 1 and len(matches) == 1:
            pairs.append(Pair(name, bases[0], matches[0], reason))
        else:
            why = _unpaired_reason(name, bases, matches)
            unpaired.update((image, why) for image in bases + matches)
    for name, matches in found[match_folder].items():
        if name not in found[base_folder]:
            unpaired.update((image, _unpaired_reason(name, [], matches)) for image in matches)
    return pairs, unpaired


def _shot(image: Path) -> tuple[Path, str]:
    """What a shot saved in several formats has in common: its folder and its stem."""
    return image.parent.absolute(), image.stem


def _other_format(chosen: Path) -> str:
    return f"the same shot as {chosen.name}, which runs (one shot in two formats)"


def _one_format_each(images: list[Path], other_formats: dict[Path, str]) -> list[Path]:
    """``images`` with one of each shot saved in several formats (one stem in one folder, as a
    camera's RAW + JPEG): the first by name that is not a RAW, else the first; each other is
    noted in ``other_formats`` with the one that runs."""
    shots: dict[tuple[Path, str], list[Path]] = {}
    for image in images:
        shots.setdefault(_shot(image), []).append(image)
    kept = []
    for formats in shots.values():
        chosen = min(formats, key=lambda image: (is_raw(image), image.name))
        kept.append(chosen)
        other_formats.update((image, _other_format(chosen)) for image in formats if image != chosen)
    return kept


def _group(
    images: list[Path], folder: Path | None, other_formats: dict[Path, str], subfolder: bool = False
) -> tuple[list[Pair], dict[Path, str]]:
    """The pairs of one folder's images (or of the images named directly, ``folder`` None);
    a ``subfolder`` of exactly two images without side names is their pair.

    A folder's ``pairs.csv`` says which format of a shot runs: an image it leaves out that is
    another format of one it lists is noted in ``other_formats``, not left for a lone shot.
    """
    if folder is not None and (folder / PAIRING_FILE).exists():  # any kind: the reader says
        listed = [_pair(found) for found in pairs_from_file(folder)]
        in_file = {image.absolute() for pair in listed for image in (pair.base, pair.match)}
        shots = {_shot(image): image for pair in listed for image in (pair.base, pair.match)}
        unlisted = {}
        for image in (image for image in images if image.absolute() not in in_file):
            if _shot(image) in shots:
                other_formats[image] = _other_format(shots[_shot(image)])
            else:
                unlisted[image] = f"not listed in {folder / PAIRING_FILE}"
        return listed, unlisted
    images = _one_format_each(images, other_formats)
    named, unpaired = _by_suffix(images)
    if subfolder and len(images) == 2 and not named:
        why = not_one_scene(*images)
        if why is None:
            return [Pair(folder.name, images[0], images[1], "folder of two images")], {}
        return [], dict.fromkeys(images, f"a folder of two, but {why}")
    if len(images) == 1:
        alone = _ALONE[folder is not None]
        return named, {image: alone if why == _NO_SIDE else why for image, why in unpaired.items()}
    sideless = [image for image, why in unpaired.items() if why == _NO_SIDE]
    if named or len(sideless) < 2:
        return named, unpaired
    by_time, left_out = pair_by_capture(sideless)
    return named + [_pair(found) for found in by_time], {
        **{image: why for image, why in unpaired.items() if why != _NO_SIDE},
        **left_out,
    }


def _pair(found: Paired) -> Pair:
    return Pair(found.name, found.base, found.match, found.reason)


def _check_names(pairs: list[Pair]) -> None:
    counts = Counter(pair.name for pair in pairs)
    clashes = sorted(name for name, count in counts.items() if count > 1)
    if clashes:
        sharing = [pair for pair in pairs if pair.name == clashes[0]]
        lone = [pair.base.name for pair in sharing if pair.lone]
        of = " and ".join(str(pair.base) for pair in sharing)
        raise ConfigError(
            f"two pairs share the name {clashes[0]!r} (of {of}): rename one, outputs would collide"
            + (f" (lone shots: {', '.join(lone)}; --lone skip skips them)" if lone else "")
        )
    by_case: dict[str, Pair] = {}
    for pair in pairs:
        other = by_case.setdefault(unicodedata.normalize("NFC", pair.name).casefold(), pair)
        if other.name != pair.name:
            raise ConfigError(
                f"the pairs {other.name!r} and {pair.name!r} differ only in case or in how their"
                " accents are encoded: on a disk that ignores those (macOS, Windows) their"
                " outputs would collide; rename one"
            )
    for pair in pairs:
        problem = name_problem(pair.name)
        if problem:
            what = "lone shot" if pair.lone else "pair"
            raise ConfigError(f"{pair.base}: the {what} name {pair.name!r} {problem}")
        if pair.name.lower() in RESERVED_NAMES or pair.name.lower().endswith(".sheet"):
            raise ConfigError(
                f"{pair.base}: a {'lone shot' if pair.lone else 'pair'} named {pair.name!r}"
                " would overwrite the run's own files in OUT (run.json, compare.*,"
                " NAME.sheet.png): rename its images"
            )


def _listing(folder: Path, unreadable: list[str]) -> list[Path]:
    """The folder's entries, sorted; none, with the reason noted, when it cannot be listed."""
    try:
        return sorted(folder.iterdir())
    except OSError as error:
        unreadable.append(f"{folder}: cannot read ({error.strerror})")
        return []


def _input_folder(path: Path, unreadable: list[str]) -> bool:
    """A subfolder that may hold a pair: not one that starfx wrote (its run summary or its
    comparison marks it), nor the shoot's overrides, nor a hidden or system one (a disk's
    ``.Trashes`` or ``$RECYCLE.BIN``, an app's thumbnails)."""
    try:
        return (
            path.is_dir()
            and not path.name.startswith((".", "$"))
            and path.name != OVERRIDES_FOLDER
            and not any((path / marker).is_file() for marker in (RUN_SUMMARY, COMPARISON))
        )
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
            unpaired[image] = _NO_SIDE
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
