"""Pairs for images whose names say nothing: a shoot's pairing file, or capture times.

A camera card holds ``IMG_0412.JPG``, ``IMG_0413.JPG``, ...: the two hand-held shots of a scene
are taken a moment apart. In a folder without ``NAME_L`` / ``NAME_R`` names:

- ``pairs.csv`` in the folder, when there, says the pairs: one ``NAME,BASE,MATCH`` line each
  (files relative to the folder; ``#`` starts a comment). Its images not listed are left out.
- Else shots are sorted by their EXIF capture time (DateTimeOriginal, with SubSecTimeOriginal
  where the camera wrote it). Shots at most ``CAPTURE_GAP_S`` apart from the same camera, of
  the same size and orientation, form a run. A run of two is a pair (the earlier is the base);
  of three or more, a burst, its first two are the pair and the rest are left out; of one, a
  lone shot, it is left out. An edit or export saved beside its photo (``IMG_0412-Edit.jpg``:
  the photo's capture time, camera and size, its name beginning with the photo's) is left out
  of the runs: it is no second shot.
- Images without a capture time are left out (``NO_CAPTURE_TIME`` says why): photos off the
  web or exported without EXIF are as often unrelated as two views of one scene, and names or
  file order say nothing of which. A wrong pair loses a result and gives stars an unrelated
  photo's depth; a lone shot still renders, and ``NAME_L`` / ``NAME_R`` names, ``pairs.csv``
  or a subfolder of the two pair them.

What is left out here, with why, ``starfx.engine.shoot.pairs`` runs as lone shots or skips.
"""

from __future__ import annotations

import csv
import datetime
import re
import time
from dataclasses import dataclass
from pathlib import Path

from starfx.engine.imaging.imageio import read_header
from starfx.engine.imaging.userfiles import read_user_text
from starfx.engine.shoot.names import name_problem, shoot_path_problem
from starfx.errors import ConfigError, InputError

PAIRING_FILE = "pairs.csv"
CAPTURE_GAP_S = 5.0  # the most two shots of one scene are apart: a breath between frames
NO_CAPTURE_TIME = (
    "no capture time to pair it by (EXIF DateTimeOriginal); NAME_L / NAME_R names, a pairs.csv"
    " or a subfolder of the two pair it"
)


@dataclass(frozen=True)
class Shot:
    path: Path
    seconds: float | None  # capture time, None when the file has none
    camera: str  # make and model
    size: tuple[int, int]
    orientation: int

    @property
    def kind(self) -> tuple[str, tuple[int, int], int]:
        """Camera, size and orientation: a pair's two shots share them."""
        return self.camera, self.size, self.orientation


@dataclass(frozen=True)
class Paired:
    """A pair found here: its name, base, match and why they are a pair."""

    name: str
    base: Path
    match: Path
    reason: str


def shot(path: Path) -> Shot:
    """The capture time, camera, size and orientation the file's header gives."""
    width, height, attributes = read_header(path)
    camera = " ".join(str(attributes.get(key, "")).strip() for key in ("Make", "Model")).strip()
    return Shot(
        path,
        capture_seconds(attributes),
        camera,
        (width, height),
        int(attributes.get("Orientation", 1) or 1),
    )


def capture_seconds(attributes: dict[str, object]) -> float | None:
    """EXIF DateTimeOriginal (``YYYY:MM:DD HH:MM:SS``) with its sub-seconds, in seconds."""
    stamp = str(attributes.get("Exif:DateTimeOriginal") or attributes.get("DateTime") or "")
    found = re.fullmatch(r"\s*(\d{4}):(\d\d):(\d\d) (\d\d):(\d\d):(\d\d)\s*", stamp)
    if found is None:
        return None
    fields = [int(part) for part in found.groups()]
    try:
        datetime.datetime(*fields)  # a camera whose clock was never set writes 0000:00:00
        seconds = time.mktime((*fields, 0, 0, -1))
    except (OverflowError, ValueError):
        return None
    sub = re.match(r"\d+", str(attributes.get("Exif:SubsecTimeOriginal") or ""))
    return seconds + (float(f"0.{sub.group(0)}") if sub else 0.0)


def not_one_scene(first: Path, second: Path) -> str | None:
    """Why the headers say two images are no pair's two shots: sizes or orientations that
    differ (the stages need one size), or capture times more than ``CAPTURE_GAP_S`` apart;
    None when nothing there says so, or a header cannot be read (the run then says why)."""
    try:
        one, other = shot(first), shot(second)
    except InputError:
        return None
    if one.size != other.size:
        sizes = " and ".join(f"{width} x {height}" for width, height in (one.size, other.size))
        return f"of different sizes ({sizes})"
    if one.orientation != other.orientation:
        return "of different orientations (EXIF)"
    if one.seconds is not None and other.seconds is not None:
        apart = abs(other.seconds - one.seconds)
        if apart > CAPTURE_GAP_S:
            return (
                f"taken {apart:.0f} s apart (capture times), more than the {CAPTURE_GAP_S:g} s"
                " of a pair's two shots"
            )
    return None


def pair_by_capture(images: list[Path]) -> tuple[list[Paired], dict[Path, str]]:
    """Pairs of the images from their capture times, and every image left out with why (those
    without a capture time among them)."""
    pairs: list[Paired] = []
    left_out: dict[Path, str] = {}
    shots = []
    for image in images:
        try:
            shots.append(shot(image))
        except InputError as error:
            left_out[image] = str(error).removeprefix(f"{image}: ")
    timed = sorted((s for s in shots if s.seconds is not None), key=lambda s: (s.seconds, s.path))
    timed, copies = _one_shot_each_moment(timed)
    left_out.update(copies)
    for run in _runs(timed):
        if len(run) == 1:
            left_out[run[0].path] = (
                f"no other shot of the same camera and size within {CAPTURE_GAP_S:g} s"
            )
            continue
        apart = run[1].seconds - run[0].seconds
        reason = f"capture time: {apart:.1f} s apart"
        if len(run) > 2:
            reason += f", the first two of a burst of {len(run)}"
            for extra in run[2:]:
                left_out[extra.path] = (
                    f"in a burst of {len(run)}: {run[0].path.name} and {run[1].path.name}"
                    " are its pair"
                )
        pairs.append(Paired(run[0].path.stem, run[0].path, run[1].path, reason))
    left_out.update((s.path, NO_CAPTURE_TIME) for s in shots if s.seconds is None)
    return pairs, left_out


def _one_shot_each_moment(shots: list[Shot]) -> tuple[list[Shot], dict[Path, str]]:
    """The shots without their copies, and the copies left out with why: an image of the same
    camera, size and moment as a photo whose name begins its own is that photo saved again (an
    edit or export beside it, ``IMG_0412-Edit.jpg``), not a second shot. Paired, the two would
    be one view twice (no depth), and the second would get no result. Shots of one moment
    named otherwise (a burst's frames where the camera writes no sub-seconds) stay."""
    moments: dict[tuple, list[Shot]] = {}
    for one in shots:
        moments.setdefault((one.kind, one.seconds), []).append(one)
    copies = {}
    for same in moments.values():
        stems = [one.path.stem.casefold() for one in same]
        photo = next(
            (one for one in same if all(s.startswith(one.path.stem.casefold()) for s in stems)),
            None,
        )
        for one in same:
            if photo is not None and one is not photo:
                copies[one.path] = (
                    f"taken at the same moment as {photo.path.name}: that shot saved again"
                    " (an edit or an export), not a second shot"
                )
    return [one for one in shots if one.path not in copies], copies


def _runs(shots: list[Shot]) -> list[list[Shot]]:
    """Runs of shots of one camera, size and orientation, each within CAPTURE_GAP_S of the one
    before among them (two cameras shooting at once interleave in time), in the order of their
    first shots."""
    runs: list[list[Shot]] = []
    open_runs: dict[tuple, list[Shot]] = {}  # the latest run of each camera, size, orientation
    for current in shots:
        kind = current.kind
        run = open_runs.get(kind)
        if run is not None and current.seconds - run[-1].seconds <= CAPTURE_GAP_S:
            run.append(current)
        else:
            open_runs[kind] = [current]
            runs.append(open_runs[kind])
    return runs


def pairs_from_file(folder: Path) -> list[Paired]:
    """The pairs ``FOLDER/pairs.csv`` lists; a ConfigError naming the line of a bad one."""
    path = folder / PAIRING_FILE
    try:
        text = read_user_text(path, "pairing file").removeprefix("\ufeff")  # a spreadsheet's BOM
    except OSError as error:
        raise ConfigError(f"{path}: cannot read the pairing file ({error.strerror})") from None
    pairs = []
    for number, line in enumerate(text.splitlines(), 1):
        content = line.split("#", 1)[0].strip()
        if not content:
            continue
        fields = [field.strip() for field in next(csv.reader([content]))]
        where = f"{path}:{number}"
        if len(fields) != 3 or not all(fields):
            raise ConfigError(f"{where}: expected NAME,BASE,MATCH, got {content!r}")
        name, base, match = fields
        problem = name_problem(name)
        if problem:
            raise ConfigError(f"{where}: the name {name!r} {problem}")
        for image in (base, match):
            problem = shoot_path_problem(image)
            if problem:
                raise ConfigError(f"{where}: {image!r} {problem}")
            if not (folder / image).is_file():
                what = "not a regular file" if (folder / image).exists() else "no such file"
                raise ConfigError(f"{where}: {image}: {what} in {folder}")
        pairs.append(Paired(name, folder / base, folder / match, f"{PAIRING_FILE} line {number}"))
    return pairs
