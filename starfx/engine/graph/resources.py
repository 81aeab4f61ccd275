"""Where the shipped pipelines and textures live: package data once installed, else the checkout."""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parents[2]
_SUFFIXES = {"pipelines": (".yaml",), "textures": (".png", ".exr", ".tif", ".tiff")}


def shipped_dir(kind: str) -> Path:
    """``pipelines`` or ``textures``: inside the installed package, or at the checkout's top."""
    installed = _PACKAGE_DIR / kind
    return installed if installed.is_dir() else _PACKAGE_DIR.parent / kind


def shipped_file(kind: str, name: str) -> Path | None:
    """A shipped file of ``kind`` (``pipelines``, ``textures``) by its exact name without
    extension; a path or a pattern names none."""
    for path in sorted(shipped_dir(kind).iterdir()):
        if path.stem == name and path.suffix.lower() in _SUFFIXES[kind]:
            return path.resolve()
    return None


def shipped_names(kind: str) -> list[str]:
    paths = shipped_dir(kind).iterdir()
    return sorted({path.stem for path in paths if path.suffix.lower() in _SUFFIXES[kind]})
