"""Finding pairs: by name, by folder, by a pairing file, by capture time."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from starfx.engine.imaging.imageio import write_image
from starfx.engine.shoot.pairing import NO_CAPTURE_TIME
from starfx.engine.shoot.pairs import discover_pairs, is_image
from starfx.errors import ConfigError


def _touch(folder: Path, *names: str) -> None:
    for name in names:
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(b"x")


def test_suffix_conventions_any_case(tmp_path: Path):
    _touch(tmp_path, "a_L.png", "a_R.png", "b_left.JPG", "b_right.JPG", "c_Base.tif", "c_MATCH.tif")
    found = discover_pairs([tmp_path])
    assert [(p.name, p.base.name, p.match.name) for p in found.pairs] == [
        ("a", "a_L.png", "a_R.png"),
        ("b", "b_left.JPG", "b_right.JPG"),
        ("c", "c_Base.tif", "c_MATCH.tif"),
    ]
    assert found.unpaired == {}


def test_subfolder_with_two_images_is_a_pair_sorted_by_name(tmp_path: Path):
    _touch(tmp_path, "street/IMG_0002.jpg", "street/IMG_0001.jpg")
    (pair,) = discover_pairs([tmp_path]).pairs
    assert (pair.name, pair.base.name, pair.match.name) == (
        "street",
        "IMG_0001.jpg",
        "IMG_0002.jpg",
    )


def test_left_and_right_folders_pair_their_images_of_the_same_name(tmp_path: Path):
    _touch(tmp_path, "drive/left/00001.png", "drive/right/00001.png", "drive/left/00002.png")
    _touch(tmp_path, "drive/right/00002.jpg", "drive/left/00003.png", "drive/right/00004.png")
    _touch(tmp_path, "drive/disp_gt/00001.png", "rig/BASE/a.tif", "rig/Match/a.tif")
    folders = [tmp_path / "drive", tmp_path / "rig"]
    with pytest.raises(ConfigError, match=r"share the name '00001'.*00001.png; --lone skip"):
        discover_pairs(folders)  # the lone shot disp_gt/00001.png would overwrite pair 00001
    found = discover_pairs(folders, lone_shots=False)
    assert [(p.name, str(p.base.relative_to(tmp_path)), p.match.name) for p in found.pairs] == [
        ("00001", "drive/left/00001.png", "00001.png"),
        ("00002", "drive/left/00002.png", "00002.jpg"),
        ("a", "rig/BASE/a.tif", "a.tif"),
    ]
    assert found.pairs[0].match == tmp_path / "drive/right/00001.png"
    assert found.pairs[0].reason == "folders left/ and right/"
    skipped = {str(path.relative_to(tmp_path)): why for path, why in found.unpaired.items()}
    assert skipped["drive/left/00003.png"] == "pair '00003' has no match image"
    assert skipped["drive/right/00004.png"] == "pair '00004' has no base image"
    assert skipped["drive/disp_gt/00001.png"] == "the only image in its folder", "another subfolder"


def test_unpaired_files_are_lone_shots_or_reported_and_skipped(tmp_path: Path):
    _touch(tmp_path, "a_L.png", "a_R.png", "lonely_L.png", "holiday.png", "notes.txt")
    found = discover_pairs([tmp_path])
    assert [(p.name, p.base.name, p.match.name, p.lone) for p in found.pairs] == [
        ("a", "a_L.png", "a_R.png", False),
        ("holiday", "holiday.png", "holiday.png", True),
        ("lonely_L", "lonely_L.png", "lonely_L.png", True),
    ]
    assert found.pairs[1].reason == "lone shot: its name has no side (NAME_L / NAME_R)"
    assert found.pairs[2].reason == "lone shot: pair 'lonely' has no match image"
    assert found.unpaired == {}
    skipping = discover_pairs([tmp_path], lone_shots=False)
    assert [p.name for p in skipping.pairs] == ["a"]
    assert sorted(p.name for p in skipping.unpaired) == ["holiday.png", "lonely_L.png"]


def test_an_image_alone_is_a_lone_shot_that_says_so(tmp_path: Path):
    _touch(tmp_path, "shoot/IMG_0412.JPG", "one/photo.png")
    (named,) = discover_pairs([tmp_path / "shoot" / "IMG_0412.JPG"]).pairs
    (in_folder,) = discover_pairs([tmp_path / "one"]).pairs
    assert (named.name, named.lone, named.reason) == (
        "IMG_0412",
        True,
        "lone shot: the only image named",
    )
    assert in_folder.reason == "lone shot: the only image in its folder"
    assert named.lone_warning == (
        "a lone shot (no match image: the only image named): stars sized from each light's own"
        " evidence, without depth"
    )
    assert discover_pairs([tmp_path / "shoot"]).pairs[0].lone_warning is not None
    _touch(tmp_path, "x_L.png", "x_R.png")
    assert discover_pairs([tmp_path / "x_L.png", tmp_path / "x_R.png"]).pairs[0].lone is False


def test_files_named_directly(tmp_path: Path):
    _touch(tmp_path, "x_L.png", "x_R.png")
    found = discover_pairs([tmp_path / "x_L.png", tmp_path / "x_R.png"])
    assert [p.name for p in found.pairs] == ["x"]


@pytest.mark.parametrize(
    "layout, words",
    [
        ((), "no stereo pairs found"),
        (("only_L.png",), r"no stereo pairs .*; only_L.png: pair 'only' has no match image$"),
        (("photo.png",), r"; photo.png: the only image in its folder$"),
        (("photo.png", "photo_L.png"), r"; photo.png: its name has no side"),
    ],
)
def test_folders_without_pairs_skipping_lone_shots_are_a_clear_error(tmp_path: Path, layout, words):
    _touch(tmp_path, *layout)
    with pytest.raises(ConfigError, match=words):
        discover_pairs([tmp_path], lone_shots=False)


def test_a_folder_without_images_is_a_clear_error(tmp_path: Path):
    _touch(tmp_path, "notes.txt")
    with pytest.raises(ConfigError, match=r": no images found \(of the formats OpenImageIO"):
        discover_pairs([tmp_path])


def test_missing_path_is_named(tmp_path: Path):
    with pytest.raises(ConfigError, match="nowhere: no such file"):
        discover_pairs([tmp_path / "nowhere"])


def test_clashing_pair_names_are_refused(tmp_path: Path):
    _touch(tmp_path, "one/a_L.png", "one/a_R.png", "two/a_L.png", "two/a_R.png")
    clash = r"share the name 'a' \(of \S+/one/a_L.png and \S+/two/a_L.png\): rename one, outputs"
    with pytest.raises(ConfigError, match=clash + " would collide$"):
        discover_pairs([tmp_path / "one", tmp_path / "two"])
    _touch(tmp_path, "three/holiday.png", "five/holiday.jpg", "four/run.png")
    with pytest.raises(ConfigError, match=r"'holiday'.*\(lone shots: holiday.png, holiday.jpg;"):
        discover_pairs([tmp_path / "three", tmp_path / "five"])
    with pytest.raises(ConfigError, match="run.png: a lone shot named 'run' would overwrite"):
        discover_pairs([tmp_path / "four"])
    assert discover_pairs([tmp_path / "one", tmp_path / "three"], lone_shots=False).pairs


def test_each_skipped_image_says_why_it_pairs_with_nothing(tmp_path: Path):
    for name in ("a_L.png", "a_left.png", "a_R.png", "b_L.png", "photo.png"):
        (tmp_path / name).write_bytes(b"x")
    for name in ("x_L.png", "x_R.png"):
        (tmp_path / name).write_bytes(b"x")
    found = discover_pairs([tmp_path], lone_shots=False)
    reasons = {path.name: why for path, why in found.unpaired.items()}
    two_bases = "2 images claim to be the base of pair 'a' (a_L.png, a_left.png); keep one"
    assert reasons == {
        "a_L.png": two_bases,
        "a_left.png": two_bases,
        "a_R.png": two_bases,
        "b_L.png": "pair 'b' has no match image",
        "photo.png": "its name has no side (NAME_L / NAME_R)",
    }


def _card(folder: Path) -> Path:
    """A camera card: ten JPEGs holding three pairs, a lone shot, a burst of three and two shots
    without EXIF, their capture times written through OpenImageIO."""
    folder.mkdir()
    shots = {  # file: seconds after 21:00:00 (None: no EXIF capture time)
        "IMG_0001.JPG": 0.0,
        "IMG_0002.JPG": 1.25,
        "IMG_0003.JPG": 60.0,  # alone
        "IMG_0004.JPG": 120.0,  # a burst of three
        "IMG_0005.JPG": 121.0,
        "IMG_0006.JPG": 122.5,
        "IMG_0007.JPG": 200.25,
        "IMG_0008.JPG": 200.75,
        "IMG_0009.JPG": None,
        "IMG_0010.JPG": None,
    }
    pixels = np.random.default_rng(0).integers(0, 255, (64, 96, 3)).astype(np.uint8)
    for name, seconds in shots.items():
        exif = {"Make": "Canon", "Model": "EOS R6", "Orientation": 1}
        if seconds is not None:
            whole = int(seconds)
            exif["Exif:DateTimeOriginal"] = f"2026:12:01 21:{whole // 60:02d}:{whole % 60:02d}"
            exif["Exif:SubsecTimeOriginal"] = f"{round((seconds - whole) * 100):02d}"
        write_image(folder / name, pixels, exif)
    return folder


def test_a_camera_card_pairs_by_capture_time_as_documented(tmp_path: Path, capsys):
    from starfx.cli import main

    card = _card(tmp_path / "card")
    assert main(["pairs", str(card), "--json", "--lone", "skip"]) == 0
    found = json.loads(capsys.readouterr().out)
    pairs = {
        p["name"]: (Path(p["base"]).name, Path(p["match"]).name, p["reason"])
        for p in found["pairs"]
    }
    assert pairs == {
        "IMG_0001": ("IMG_0001.JPG", "IMG_0002.JPG", "capture time: 1.2 s apart"),
        "IMG_0004": (
            "IMG_0004.JPG",
            "IMG_0005.JPG",
            "capture time: 1.0 s apart, the first two of a burst of 3",
        ),
        "IMG_0007": ("IMG_0007.JPG", "IMG_0008.JPG", "capture time: 0.5 s apart"),
    }
    skipped = {Path(path).name: why for path, why in found["skipped"].items()}
    assert skipped == {
        "IMG_0003.JPG": "no other shot of the same camera and size within 5 s",
        "IMG_0006.JPG": "in a burst of 3: IMG_0004.JPG and IMG_0005.JPG are its pair",
        "IMG_0009.JPG": NO_CAPTURE_TIME,
        "IMG_0010.JPG": NO_CAPTURE_TIME,
    }
    assert main(["pairs", str(card), "--json"]) == 0
    found = json.loads(capsys.readouterr().out)
    lone = {p["name"]: (p["base"], p["match"], p["reason"]) for p in found["pairs"] if p["lone"]}
    assert lone == {
        "IMG_0003": (
            str(card / "IMG_0003.JPG"),
            None,
            "lone shot: no other shot of the same camera and size within 5 s",
        ),
        "IMG_0006": (
            str(card / "IMG_0006.JPG"),
            None,
            "lone shot: in a burst of 3: IMG_0004.JPG and IMG_0005.JPG are its pair",
        ),
        **{
            name: (str(card / f"{name}.JPG"), None, f"lone shot: {NO_CAPTURE_TIME}")
            for name in ("IMG_0009", "IMG_0010")
        },
    }
    assert len(found["pairs"]) == 7 and found["skipped"] == {}
    assert main(["pairs", str(card)]) == 0
    lines = capsys.readouterr().out.splitlines()
    lone_line = "(lone shot: no other shot of the same camera and size within 5 s)"
    assert f"IMG_0003  {card / 'IMG_0003.JPG'}  {lone_line}" in lines
    assert f"IMG_0001  {card / 'IMG_0001.JPG'} + IMG_0002.JPG  (capture time: 1.2 s apart)" in lines


def test_a_pairing_file_overrides_and_a_bad_line_is_named(tmp_path: Path, capsys):
    from starfx.cli import main

    card = _card(tmp_path / "card")
    (card / "pairs.csv").write_text(
        "# name, base, match\nstreet, IMG_0003.JPG, IMG_0001.JPG\n\n"
        "bridge,IMG_0010.JPG,IMG_0009.JPG\n"
    )
    found = discover_pairs([card], lone_shots=False)
    assert [(p.name, p.base.name, p.match.name, p.reason) for p in found.pairs] == [
        ("bridge", "IMG_0010.JPG", "IMG_0009.JPG", "pairs.csv line 4"),
        ("street", "IMG_0003.JPG", "IMG_0001.JPG", "pairs.csv line 2"),
    ]
    assert found.unpaired[card / "IMG_0002.JPG"] == f"not listed in {card / 'pairs.csv'}"
    lone = {p.name: p.reason for p in discover_pairs([card]).pairs if p.lone}
    assert sorted(lone) == ["IMG_0002", "IMG_0004", "IMG_0005", "IMG_0006", "IMG_0007", "IMG_0008"]
    assert lone["IMG_0002"] == f"lone shot: not listed in {card / 'pairs.csv'}"
    (card / "pairs.csv").write_text(
        "street, IMG_0003.JPG, IMG_0001.JPG\nalone,IMG_0002.JPG,IMG_0002.JPG\n"
    )
    (listed,) = [p for p in discover_pairs([card], lone_shots=False).pairs if p.lone]
    assert (listed.name, listed.reason) == ("alone", "pairs.csv line 2")
    (card / "pairs.csv").write_text("street, IMG_0003.JPG, IMG_0001.JPG\nbroken IMG_0004.JPG\n")
    assert main(["pairs", str(card)]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    where = card / "pairs.csv"
    assert error == [
        f"starfx: error: {where}:2: expected NAME,BASE,MATCH, got 'broken IMG_0004.JPG'"
    ]
    (card / "pairs.csv").write_text("street, IMG_0003.JPG, IMG_9999.JPG\n")
    with pytest.raises(ConfigError, match=r"pairs.csv:1: IMG_9999.JPG: no such file"):
        discover_pairs([card])


def test_every_format_openimageio_reads_is_an_image(tmp_path: Path):
    for suffix in (".jxl", ".psd", ".jp2", ".exr", ".tga", ".JPG"):
        (tmp_path / f"x{suffix}").write_bytes(b"x")
        assert is_image(tmp_path / f"x{suffix}"), suffix
    (tmp_path / "notes.txt").write_text("x")
    assert not is_image(tmp_path / "notes.txt")


def test_a_run_says_how_each_pair_was_found_and_what_it_skipped(demo_run, tmp_path: Path):
    from conftest import run_starfx

    from starfx.engine.imaging.imageio import read_image

    card = tmp_path / "card"
    card.mkdir()
    for number, side in ((1, "base"), (2, "match"), (3, "base")):
        stamp = f"2026:12:01 21:00:{[0, 1, 40][number - 1]:02d}"
        pixels = read_image(demo_run.manifest()[side]).pixels
        write_image(card / f"IMG_{number:04d}.JPG", pixels, {"Exif:DateTimeOriginal": stamp})
    run = run_starfx(str(card), "--lone", "skip", out=tmp_path / "out", cache=tmp_path / "cache")
    assert run.returncode == 0, run.stderr
    assert (
        "starfx: 1 pair (1 by capture time), 0 lone shots, 1 image skipped; `starfx pairs` says why"
    ) in run.stderr
    assert f"starfx: skipped {card / 'IMG_0003.JPG'}: no other shot of the same" in run.stderr
    summary = json.loads((tmp_path / "out" / "run.json").read_text())
    assert summary["pairs"]["IMG_0001"]["paired_by"] == "capture time: 1.0 s apart"
    assert summary["pairs"]["IMG_0001"]["lone"] is False
    assert list(summary["skipped"]) == [str(card / "IMG_0003.JPG")]
    assert run.manifest("IMG_0001")["paired_by"] == "capture time: 1.0 s apart"
    assert "starfx: 1 of 1 pairs rendered into" in run.stderr


def _photos(folder: Path, names: list[str], stamps: dict[str, str] | None = None) -> Path:
    """Unrelated 512 x 512 JPEGs, as downloaded or exported: no EXIF unless ``stamps`` gives a
    file its DateTimeOriginal."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(1)
    for name in names:
        exif = {"Exif:DateTimeOriginal": stamps[name]} if stamps and name in stamps else {}
        write_image(folder / name, rng.integers(0, 255, (512, 512, 3)).astype(np.uint8), exif)
    return folder


def test_photos_without_capture_times_are_each_a_lone_shot_saying_why(tmp_path: Path, capsys):
    from starfx.cli import main

    names = [f"night{number:02d}.jpg" for number in range(10)]
    folder = _photos(tmp_path / "downloads", names)
    found = discover_pairs([folder])
    assert [(p.name, p.base.name, p.lone, p.reason) for p in found.pairs] == [
        (Path(name).stem, name, True, f"lone shot: {NO_CAPTURE_TIME}") for name in names
    ]
    assert found.unpaired == {}
    with pytest.raises(ConfigError, match=r"no stereo pairs found .*; night00.jpg: no capture"):
        discover_pairs([folder], lone_shots=False)
    assert main(["pairs", str(folder)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == [
        f"{Path(name).stem}  {folder / name}  (lone shot: no capture time to pair it by (EXIF"
        " DateTimeOriginal); NAME_L / NAME_R names, a pairs.csv or a subfolder of the two pair"
        " it)"
        for name in names
    ]


def test_two_loose_photos_pair_by_names_capture_times_pairs_csv_or_a_subfolder(tmp_path: Path):
    def found(folder: Path) -> list[tuple[str, str, str, str]]:
        pairs = discover_pairs([folder]).pairs
        return [(p.name, p.base.name, p.match.name, p.reason) for p in pairs]

    untimed = _photos(tmp_path / "untimed", ["a.jpg", "b.jpg"])
    assert found(untimed) == [
        ("a", "a.jpg", "a.jpg", f"lone shot: {NO_CAPTURE_TIME}"),
        ("b", "b.jpg", "b.jpg", f"lone shot: {NO_CAPTURE_TIME}"),
    ]
    named = [untimed / "a.jpg", untimed / "b.jpg"]  # named directly: no better a pair
    assert [p.lone for p in discover_pairs(named).pairs] == [True, True]
    stamps = {"a.jpg": "2026:12:01 21:00:00", "b.jpg": "2026:12:01 21:00:03"}
    timed = _photos(tmp_path / "timed", ["a.jpg", "b.jpg"], stamps)
    assert found(timed) == [("a", "a.jpg", "b.jpg", "capture time: 3.0 s apart")]
    one_timed = _photos(tmp_path / "one-timed", ["a.jpg", "b.jpg"], {"a.jpg": stamps["a.jpg"]})
    assert [reason for *_, reason in found(one_timed)] == [
        "lone shot: no other shot of the same camera and size within 5 s",
        f"lone shot: {NO_CAPTURE_TIME}",
    ]
    listed = _photos(tmp_path / "listed", ["a.jpg", "b.jpg", "c.jpg"], {"c.jpg": stamps["a.jpg"]})
    (listed / "pairs.csv").write_text("street,b.jpg,a.jpg\n")
    assert found(listed) == [
        ("c", "c.jpg", "c.jpg", f"lone shot: not listed in {listed / 'pairs.csv'}"),
        ("street", "b.jpg", "a.jpg", "pairs.csv line 1"),
    ]
    sided = _photos(tmp_path / "sided", ["a_L.jpg", "a_R.jpg"])
    assert found(sided) == [("a", "a_L.jpg", "a_R.jpg", "names: _L / _R")]
    shoot = _photos(tmp_path / "shoot" / "street", ["b.jpg", "a.jpg"]).parent
    assert found(shoot) == [("street", "a.jpg", "b.jpg", "folder of two images")]


def _shots(folder: Path, shots: dict[str, tuple[str, str]]) -> Path:
    """JPEGs named as ``shots`` says: file -> (camera model, EXIF DateTimeOriginal)."""
    folder.mkdir()
    pixels = np.random.default_rng(1).integers(0, 255, (64, 96, 3)).astype(np.uint8)
    for name, (model, stamp) in shots.items():
        exif = {"Make": "Canon", "Model": model, "Exif:DateTimeOriginal": stamp}
        write_image(folder / name, pixels, exif)
    return folder


def test_a_camera_whose_clock_was_never_set_has_no_capture_time(tmp_path: Path):
    unset = {f"IMG_{i:04d}.JPG": ("EOS R6", "0000:00:00 00:00:00") for i in range(6)}
    found = discover_pairs([_shots(tmp_path / "card", unset)])
    assert len(found.pairs) == 6 and all(pair.lone for pair in found.pairs), "no burst of six"
    assert {pair.reason for pair in found.pairs} == {f"lone shot: {NO_CAPTURE_TIME}"}


def test_two_cameras_shooting_at_once_pair_each_its_own_shots(tmp_path: Path):
    interleaved = {
        "A_0001.JPG": ("EOS R6", "2026:12:01 21:00:00"),
        "B_0001.JPG": ("EOS R5", "2026:12:01 21:00:01"),
        "A_0002.JPG": ("EOS R6", "2026:12:01 21:00:02"),
        "B_0002.JPG": ("EOS R5", "2026:12:01 21:00:03"),
    }
    found = discover_pairs([_shots(tmp_path / "card", interleaved)], lone_shots=False)
    assert [(p.base.name, p.match.name, p.reason) for p in found.pairs] == [
        ("A_0001.JPG", "A_0002.JPG", "capture time: 2.0 s apart"),
        ("B_0001.JPG", "B_0002.JPG", "capture time: 2.0 s apart"),
    ]
    assert found.unpaired == {}


def test_a_shot_in_two_formats_runs_once_from_the_rendered_one(tmp_path: Path):
    """A camera's RAW + JPEG (and an export beside its photo): one shot, not a pair of itself,
    and not two lone shots whose outputs collide. The RAWs here hold no RAW: they are never read."""
    stamps = {"IMG_0001": "2026:12:01 21:00:00", "IMG_0002": "2026:12:01 21:00:01"}
    card = _shots(tmp_path / "card", {f"{n}.JPG": ("EOS R6", t) for n, t in stamps.items()})
    _touch(card, "IMG_0001.CR2", "IMG_0002.CR2", "IMG_0002.tif")
    _touch(tmp_path, "named/night_L.jpg", "named/night_L.dng", "named/night_R.jpg")
    _touch(tmp_path, "named/night_R.dng", "named/street/a.JPG", "named/street/a.ARW")
    found = discover_pairs([card, tmp_path / "named"])
    assert [(p.name, p.base.name, p.match.name, p.lone) for p in found.pairs] == [
        ("IMG_0001", "IMG_0001.JPG", "IMG_0002.JPG", False),
        ("a", "a.JPG", "a.JPG", True),  # the folder of a shot in two formats: a lone shot
        ("night", "night_L.jpg", "night_R.jpg", False),
    ]
    skipped = {path.relative_to(tmp_path).as_posix(): why for path, why in found.unpaired.items()}
    assert skipped == {
        "card/IMG_0001.CR2": "the same shot as IMG_0001.JPG, which runs (one shot in two formats)",
        "card/IMG_0002.CR2": "the same shot as IMG_0002.JPG, which runs (one shot in two formats)",
        "card/IMG_0002.tif": "the same shot as IMG_0002.JPG, which runs (one shot in two formats)",
        "named/night_L.dng": "the same shot as night_L.jpg, which runs (one shot in two formats)",
        "named/night_R.dng": "the same shot as night_R.jpg, which runs (one shot in two formats)",
        "named/street/a.ARW": "the same shot as a.JPG, which runs (one shot in two formats)",
    }
    # Named directly, or with lone shots skipped, the other format is still skipped, not run.
    direct = discover_pairs([card / "IMG_0001.CR2", card / "IMG_0001.JPG"])
    assert [p.base.name for p in direct.pairs] == ["IMG_0001.JPG"]
    assert list(direct.unpaired) == [card / "IMG_0001.CR2"]
    assert card / "IMG_0001.CR2" in discover_pairs([card], lone_shots=False).unpaired
    # A pairs.csv that names the RAWs runs them, and the JPEGs are the ones left out.
    (card / "pairs.csv").write_text("night,IMG_0001.CR2,IMG_0002.CR2\n")
    listed = discover_pairs([card])
    assert [(p.name, p.base.name, p.match.name) for p in listed.pairs] == [
        ("night", "IMG_0001.CR2", "IMG_0002.CR2")
    ]
    assert {path.name: why.split(",")[0] for path, why in listed.unpaired.items()} == {
        "IMG_0001.JPG": "the same shot as IMG_0001.CR2",
        "IMG_0002.JPG": "the same shot as IMG_0002.CR2",
        "IMG_0002.tif": "the same shot as IMG_0002.CR2",
    }
    # A RAW alone runs.
    _touch(tmp_path, "raws/IMG_0003.CR2")
    assert [p.base.name for p in discover_pairs([tmp_path / "raws"]).pairs] == ["IMG_0003.CR2"]


def test_a_run_names_the_first_skipped_images_and_counts_the_rest(tmp_path: Path, capsys):
    from starfx.commands.run import SKIPS_SAID, input_pairs

    _touch(tmp_path, "card/x_L.png", "card/x_R.png")
    _touch(tmp_path, *(f"card/IMG_{n:04d}.JPG" for n in range(SKIPS_SAID + 2)))
    _touch(tmp_path, *(f"card/IMG_{n:04d}.CR2" for n in range(SKIPS_SAID + 2)))
    pairs, skipped, unreadable = input_pairs([tmp_path / "card"], tmp_path / "out")
    assert [pair.name for pair in pairs if not pair.lone] == ["x"] and unreadable == 0
    assert sorted(Path(image).suffix for image in skipped) == [".CR2"] * (SKIPS_SAID + 2)
    said = capsys.readouterr().err.splitlines()
    assert len(said) == SKIPS_SAID + 1 and all(line.startswith("starfx: skipped") for line in said)
    assert said[-1] == "starfx: skipped 2 more images; `starfx pairs` says why"


def test_a_camera_card_is_searched_at_every_depth_and_its_folders_of_two_kept_apart(
    tmp_path: Path,
):
    """``starfx run CARD`` finds ``DCIM/100CANON/`` and the other folders down to any depth,
    but not hidden ones (a disk's trash), a comparison's output nor a folder a link leads
    back to. A folder of two
    shots minutes apart by their capture times is two lone shots, not a pair: the second
    would get no result and the first an unrelated photo's depth."""
    card = tmp_path / "card"
    dcim = card / "DCIM"
    dcim.mkdir(parents=True)
    _shots(
        dcim / "100CANON",
        {
            "IMG_0001.JPG": ("EOS R6", "2026:12:01 21:00:00"),
            "IMG_0002.JPG": ("EOS R6", "2026:12:01 21:03:10"),
        },
    )
    _shots(
        dcim / "101CANON",
        {
            "IMG_0003.JPG": ("EOS R6", "2026:12:01 21:10:00"),
            "IMG_0004.JPG": ("EOS R6", "2026:12:01 21:10:02"),
            "IMG_0005.JPG": ("EOS R6", "2026:12:01 21:20:00"),
        },
    )
    _shots(
        dcim / "102CANON",
        {
            "IMG_0006.JPG": ("EOS R6", "2026:12:01 21:30:00"),
            "IMG_0007.JPG": ("EOS R6", "2026:12:01 21:30:01"),
        },
    )
    _photos(card / ".Trashes" / "501", ["deleted.jpg"])
    _photos(card / "$RECYCLE.BIN" / "S-1-5-21", ["$R1X2Y3.JPG"])
    _photos(card / "ab" / "previews" / "IMG_0001", ["original.png", "difference.png"])
    (card / "ab" / "compare.json").write_text("{}")  # a comparison written into the card
    (dcim / "101CANON" / "back").symlink_to(card, target_is_directory=True)
    found = discover_pairs([card])
    by_name = {pair.name: pair for pair in found.pairs}
    assert sorted(by_name) == ["102CANON", "IMG_0001", "IMG_0002", "IMG_0003", "IMG_0005"]
    assert by_name["IMG_0003"].match.name == "IMG_0004.JPG"
    assert by_name["102CANON"].reason == "folder of two images"
    assert by_name["IMG_0001"].lone and by_name["IMG_0002"].lone
    assert by_name["IMG_0002"].reason == (
        "lone shot: a folder of two, but taken 190 s apart (capture times), more than the 5 s"
        " of a pair's two shots"
    )
    assert not found.unreadable


def test_a_folder_of_two_images_of_different_sizes_is_two_lone_shots(tmp_path: Path):
    """A folder of a photo and its crop, or of two exports, is no pair: the stages need one
    size, and as a pair both would fail. Each is a lone shot, saying why."""
    folder = tmp_path / "shoot" / "best"
    folder.mkdir(parents=True)
    pixels = np.random.default_rng(1).integers(0, 255, (64, 96, 3)).astype(np.uint8)
    write_image(folder / "harbour.jpg", pixels)
    write_image(folder / "harbour-crop.jpg", pixels[:48, :80])
    found = discover_pairs([tmp_path / "shoot"])
    by_name = {pair.name: pair for pair in found.pairs}
    assert sorted(by_name) == ["harbour", "harbour-crop"]
    assert by_name["harbour"].lone and by_name["harbour-crop"].lone
    assert by_name["harbour"].reason == (
        "lone shot: a folder of two, but of different sizes (80 x 48 and 96 x 64)"
    )


def test_an_edit_saved_beside_its_photo_is_no_second_shot(tmp_path: Path):
    """Lightroom's export to the photo's own folder keeps its capture time: by time alone,
    IMG_0001 and IMG_0001-Edit would be a pair 0 s apart (one view twice, no depth), and the
    true second shot IMG_0002 a burst's leftover. The edit runs alone; the pair holds."""
    card = _shots(
        tmp_path / "card",
        {
            "IMG_0001.JPG": ("EOS R6", "2026:12:01 21:00:00"),
            "IMG_0001-Edit.jpg": ("EOS R6", "2026:12:01 21:00:00"),
            "IMG_0002.JPG": ("EOS R6", "2026:12:01 21:00:02"),
            "IMG_0003.JPG": ("EOS R6", "2026:12:01 21:05:00"),  # a burst's frames in one
            "IMG_0004.JPG": ("EOS R6", "2026:12:01 21:05:00"),  # second, no sub-seconds
        },
    )
    by_name = {pair.name: pair for pair in discover_pairs([card]).pairs}
    assert sorted(by_name) == ["IMG_0001", "IMG_0001-Edit", "IMG_0003"]
    assert by_name["IMG_0001"].match.name == "IMG_0002.JPG"
    assert by_name["IMG_0001-Edit"].reason == (
        "lone shot: taken at the same moment as IMG_0001.JPG: that shot saved again (an edit or"
        " an export), not a second shot"
    )
    assert by_name["IMG_0003"].match.name == "IMG_0004.JPG"
