"""What the compare page shows of one pair: each variant's result and its size, against the
reference (PSNR, a difference heat map), the original photo to flip against, the previews of
the nodes that differ, and the stars of every variant side by side. Everything it shows is
copied into ``OUT/previews/PAIR/``, so the page does not depend on the cache or the input
folders."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from starfx.engine.graph.overrides import overrides_notice
from starfx.engine.imaging.imageio import read_image, upright, write_image
from starfx.errors import InputError
from starfx.pixels import to_preview, to_unit
from starfx.report.previews import node_previews
from starfx.report.sheet import sheet_path
from starfx.report.stars import star_table

if TYPE_CHECKING:
    from starfx.report.compare import VariantRun

PREVIEWS_FOLDER = "previews"  # OUT/previews/PAIR/VARIANT/: what the page shows, copied
# Formats a browser shows; other results (TIFF, EXR) get an 8-bit PNG copy for the page.
_BROWSER_SUFFIXES = {".png", ".jpg", ".jpeg", ".webp", ".gif", ".bmp"}
_DIFFERENCE_MAX_SIDE = 1600  # px: a heat map shows where, not each pixel


def pair_comparison(
    runs: list[VariantRun], index: int, nodes: dict[str, Any], out_dir: Path
) -> dict[str, Any]:
    """The pair's entry of compare.json, its pictures written into OUT/previews/PAIR/."""
    pair = runs[0].plans[index].pair
    differing = [
        name
        for name, node in nodes.items()
        if len(node["keys"][pair.name]) < len(runs)
        or len(set(node["keys"][pair.name].values())) > 1
    ]
    reference = _result_pixels(runs[0].manifests[index])
    variants = {}
    size = None if reference is None else [reference.shape[1], reference.shape[0]]
    for number, run in enumerate(runs):
        manifest = run.manifests[index]
        pixels = _result_pixels(manifest)
        if size is None and pixels is not None:
            size = [pixels.shape[1], pixels.shape[0]]
        luminances = [
            h["luminance"] for h in manifest["highlights"] if h.get("luminance") is not None
        ]
        folder = out_dir / run.variant.name
        sheet = sheet_path(folder, pair.name)
        variants[run.variant.name] = {
            "status": manifest["status"],
            "error": manifest["error"],
            "seconds": manifest["seconds"],
            "highlights": len(manifest["highlights"]),
            "stars": sum(1 for value in luminances if value > 0),
            "luminance_mean": float(np.mean(luminances)) if luminances else None,
            "luminance_max": float(np.max(luminances)) if luminances else None,
            **_difference(reference, pixels),
            "computed": [n for n, record in manifest["nodes"].items() if not record["cached"]],
            "cached": [n for n, record in manifest["nodes"].items() if record["cached"]],
            "image": _relative(Path(manifest["output"]["path"]), out_dir)
            if "output" in manifest
            else None,
            "display": _display_image(manifest, pixels, run.variant.name, out_dir),
            "difference": None
            if number == 0
            else _difference_map(reference, pixels, out_dir, pair.name, run.variant.name),
            "manifest": _relative(folder / f"{pair.name}.json", out_dir),
            "sheet": _relative(sheet, out_dir) if sheet.is_file() else None,
            "previews": _copied_previews(manifest, differing, run.variant.name, out_dir),
        }
    manifests = {run.variant.name: run.manifests[index] for run in runs}
    return {
        "differing_nodes": differing,
        "overrides": overrides_notice(runs[0].manifests[index].get("overrides")),
        "original": _original(pair.base, pair.name, out_dir),
        "size": size,  # [width, height] of the results, upright: the page's views' shape
        "stars": star_table(manifests),
        "variants": variants,
    }


def _result_pixels(manifest: dict[str, Any]) -> np.ndarray | None:
    """The pair's result, upright, from its file; None when the pair failed."""
    if "output" not in manifest:
        return None
    result = read_image(Path(manifest["output"]["path"]))
    return upright(result.pixels, result.orientation)


def _difference(reference: np.ndarray | None, pixels: np.ndarray | None) -> dict[str, Any]:
    """PSNR in dB of ``pixels`` against ``reference``, both scaled to full scale 1.0; None when
    either is missing, their sizes differ, or they are identical (then ``identical`` says so)."""
    if reference is None or pixels is None or reference.shape != pixels.shape:
        return {"psnr_db": None, "identical": None}
    error = np.mean((to_unit(pixels).astype(np.float64) - to_unit(reference)) ** 2)
    if error == 0:
        return {"psnr_db": None, "identical": True}
    return {"psnr_db": float(10 * np.log10(1.0 / error)), "identical": False}


def _difference_map(
    reference: np.ndarray | None, pixels: np.ndarray | None, out_dir: Path, pair: str, name: str
) -> dict[str, Any] | None:
    """Where the result differs from the reference's: the largest change of a channel at each
    pixel, as a heat map (inferno: black unchanged, white the largest change); and that
    largest change, in full scale. None when either result is missing or the sizes differ."""
    if reference is None or pixels is None or reference.shape != pixels.shape:
        return None
    change = np.abs(to_unit(pixels) - to_unit(reference)).max(axis=2)
    largest = float(change.max())
    level = change / largest if largest > 0 else change
    shrunk = to_preview(level.astype(np.float32), _DIFFERENCE_MAX_SIDE)[:, :, 0]
    heat = cv2.applyColorMap(shrunk, cv2.COLORMAP_INFERNO)[:, :, ::-1]
    target = out_dir / PREVIEWS_FOLDER / pair / name / "difference.png"
    write_image(target, np.ascontiguousarray(heat))
    return {"path": _relative(target, out_dir), "largest": largest}


def _original(base: Path, pair: str, out_dir: Path) -> str | None:
    """The base photo as the page shows it (upright, 8-bit PNG), to flip the results against;
    None when it cannot be read."""
    try:
        photo = read_image(base)
    except InputError:
        return None
    pixels = upright(photo.pixels, photo.orientation)
    target = out_dir / PREVIEWS_FOLDER / pair / "original.png"
    write_image(target, to_preview(pixels, max_side=max(pixels.shape[:2])))
    return _relative(target, out_dir)


def _display_image(
    manifest: dict[str, Any], pixels: np.ndarray | None, variant: str, out_dir: Path
) -> str | None:
    """The result as the page shows it: the written file if a browser reads its format, else
    an 8-bit PNG copy at full size."""
    if pixels is None:
        return None
    written = Path(manifest["output"]["path"])
    if written.suffix.lower() in _BROWSER_SUFFIXES:
        return _relative(written, out_dir)
    copy = out_dir / PREVIEWS_FOLDER / manifest["pair"] / variant / "result.png"
    write_image(copy, to_preview(pixels, max_side=max(pixels.shape[:2])))
    return _relative(copy, out_dir)


def _copied_previews(
    manifest: dict[str, Any], nodes: list[str], variant: str, out_dir: Path
) -> dict[str, list[dict[str, str]]]:
    """The previews of ``nodes`` copied to ``OUT/previews/PAIR/VARIANT/`` as PNG."""
    copied: dict[str, list[dict[str, str]]] = {}
    for node in nodes:
        if node not in manifest["nodes"]:
            continue
        for preview in node_previews(manifest, node):
            target = (
                out_dir
                / PREVIEWS_FOLDER
                / manifest["pair"]
                / variant
                / f"{node}.{preview.artifact}.png"
            )
            write_image(target, preview.pixels())
            copied.setdefault(node, []).append(
                {
                    "artifact": preview.artifact,
                    "caption": preview.caption,
                    "path": _relative(target, out_dir),
                }
            )
    return copied


def _relative(path: Path, out_dir: Path) -> str:
    return path.resolve().relative_to(out_dir.resolve()).as_posix()
