"""The compare page's star table: each light that some variant starred, and what every
variant made of it (its star, or why it has none)."""

from __future__ import annotations

import math
from typing import Any

from starfx.api import node_entry
from starfx.errors import StarfxError

_NEAR_PX = 4.0  # two variants' regions this close (or within the radius) are one light
_NOT_A_LIGHT = ("too small",)  # rejections too common to name: specks, hot pixels


def star_table(manifests: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows, brightest star first: ``x``, ``y`` and per variant a cell, ``star`` (V_S, colour
    class, disparity used) or ``rejected`` (the reason: a highlight test, or the luminance
    stage's glint / reflection) or ``missing`` (no region there)."""
    found = {name: _regions(manifest) for name, manifest in manifests.items()}
    rows: list[dict[str, Any]] = []
    for regions in found.values():
        for region in regions:
            if region["luminance"] and not _row_at(rows, region):
                rows.append({"x": region["x"], "y": region["y"], "radius": region["radius"]})
    for row in rows:
        row["variants"] = {name: _cell(_match(row, regions)) for name, regions in found.items()}
    rows.sort(key=lambda row: -max(cell.get("luminance", 0.0) for cell in row["variants"].values()))
    return [
        {"x": round(row["x"], 1), "y": round(row["y"], 1), "variants": row["variants"]}
        for row in rows
    ]


def _regions(manifest: dict[str, Any]) -> list[dict[str, Any]]:
    """The manifest's highlights, then the regions its highlight stage rejected."""
    regions = [
        {
            "x": record["x"],
            "y": record["y"],
            "radius": record.get("radius_px") or 0.0,
            "luminance": record.get("luminance") or 0.0,
            "color_class": record.get("color_class"),
            "disparity": record.get("disparity_used"),
            "rejected": record.get("rejected"),
        }
        for record in manifest["highlights"]
    ]
    for name, node in manifest["nodes"].items():
        if "rejected" not in node["artifacts"]:
            continue
        try:
            rejected = node_entry(manifest, name).load("rejected")
        except StarfxError:
            continue  # the entry is gone: the table shows what the manifest holds
        regions += [
            {
                "x": record["x"],
                "y": record["y"],
                "radius": record.get("radius_px") or 0.0,
                "luminance": 0.0,
                "rejected": record["reason"],
            }
            for record in rejected
            if record.get("reason") not in _NOT_A_LIGHT
        ]
    return regions


def _near(row: dict[str, Any], region: dict[str, Any]) -> bool:
    reach = max(_NEAR_PX, row["radius"], region["radius"])
    return math.hypot(row["x"] - region["x"], row["y"] - region["y"]) <= reach


def _row_at(rows: list[dict[str, Any]], region: dict[str, Any]) -> bool:
    return any(_near(row, region) for row in rows)


def _match(row: dict[str, Any], regions: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The variant's region at the row's light, a star before a rejection."""
    near = [region for region in regions if _near(row, region)]
    return max(near, key=lambda region: region["luminance"], default=None)


def _cell(region: dict[str, Any] | None) -> dict[str, Any]:
    if region is None:
        return {"missing": True}
    if region["luminance"] > 0:
        return {
            "luminance": round(region["luminance"], 4),
            "color_class": region["color_class"],
            "disparity": None if region["disparity"] is None else round(region["disparity"], 2),
        }
    return {"rejected": region["rejected"] or "no star (V_S 0)"}
