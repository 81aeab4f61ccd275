from pathlib import Path

import pytest

from starfx.engine.pairs import discover_pairs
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


def test_unpaired_files_are_reported_and_skipped(tmp_path: Path):
    _touch(tmp_path, "a_L.png", "a_R.png", "lonely_L.png", "holiday.png", "notes.txt")
    found = discover_pairs([tmp_path])
    assert [p.name for p in found.pairs] == ["a"]
    assert sorted(p.name for p in found.unpaired) == ["holiday.png", "lonely_L.png"]


def test_files_named_directly(tmp_path: Path):
    _touch(tmp_path, "x_L.png", "x_R.png")
    found = discover_pairs([tmp_path / "x_L.png", tmp_path / "x_R.png"])
    assert [p.name for p in found.pairs] == ["x"]


@pytest.mark.parametrize(
    "layout, words",
    [((), "no stereo pairs"), (("only_L.png",), "no stereo pairs")],
)
def test_folders_without_pairs_are_a_clear_error(tmp_path: Path, layout, words):
    _touch(tmp_path, *layout)
    with pytest.raises(ConfigError, match=words):
        discover_pairs([tmp_path])


def test_missing_path_is_named(tmp_path: Path):
    with pytest.raises(ConfigError, match="nowhere: no such file"):
        discover_pairs([tmp_path / "nowhere"])


def test_clashing_pair_names_are_refused(tmp_path: Path):
    _touch(tmp_path, "one/a_L.png", "one/a_R.png", "two/a_L.png", "two/a_R.png")
    with pytest.raises(ConfigError, match="share the name 'a'"):
        discover_pairs([tmp_path / "one", tmp_path / "two"])


def test_each_skipped_image_says_why_it_pairs_with_nothing(tmp_path: Path):
    for name in ("a_L.png", "a_L.jpg", "a_R.png", "b_L.png", "photo.png"):
        (tmp_path / name).write_bytes(b"x")
    for name in ("x_L.png", "x_R.png"):
        (tmp_path / name).write_bytes(b"x")
    reasons = {path.name: why for path, why in discover_pairs([tmp_path]).unpaired.items()}
    two_bases = "2 images claim to be the base of pair 'a' (a_L.jpg, a_L.png); keep one"
    assert reasons == {
        "a_L.jpg": two_bases,
        "a_L.png": two_bases,
        "a_R.png": two_bases,
        "b_L.png": "pair 'b' has no match image",
        "photo.png": "its name has no side (NAME_L / NAME_R)",
    }
