"""Where the shipped pipelines and textures live: package data once installed, else the checkout."""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent.parent


def shipped_dir(kind: str) -> Path:
    """``pipelines`` or ``textures``: inside the installed package, or at the checkout's top."""
    installed = _PACKAGE_DIR / kind
    return installed if installed.is_dir() else _PACKAGE_DIR.parent / kind


def shipped_pipeline(name: str) -> Path | None:
    path = shipped_dir("pipelines") / f"{name}.yaml"
    return path.resolve() if path.is_file() else None


def shipped_file(kind: str, name: str) -> Path | None:
    """A shipped image of ``kind`` (``textures``) by its name without extension."""
    for path in sorted(shipped_dir(kind).glob(f"{name}.*")):
        if path.suffix.lower() in (".png", ".exr", ".tif", ".tiff"):
            return path.resolve()
    return None


def shipped_names(kind: str) -> list[str]:
    return sorted(
        {path.stem for path in shipped_dir(kind).iterdir() if not path.name.startswith(".")}
    )
