"""What a photographer reads of each variant of a comparison (``compare.json``): the pairs it
rendered, its stars, the params it changes from the reference; and the order the variants are
listed in (``--rank``): as given, by stars, or by PSNR against the reference (only then is
PSNR shown)."""

from __future__ import annotations

import json
from typing import Any

RANKS = ("given", "stars", "psnr")


def variant_changes(nodes: dict[str, Any], name: str, reference: str) -> list[str]:
    """``NODE.PARAM=VALUE`` for every param whose value in variant ``name`` is not the
    reference's, ``NODE.impl=IMPL`` for another implementation, ``no NODE`` for a node it lacks."""
    changes = []
    for node_name, node in nodes.items():
        if name in node["missing_in"]:
            changes.append(f"no {node_name}")
            continue
        impl = node["impl"].get(name)
        if impl != node["impl"].get(reference):
            changes.append(f"{node_name}.impl={impl.partition('/')[2]}")
        for param, by_variant in node["param_values"].items():
            value = by_variant.get(name)
            if name in by_variant and _text(value) != _text(by_variant.get(reference)):
                changes.append(f"{node_name}.{param}={_text(value)}")
    return changes


def variant_totals(comparison: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Per variant over every pair: ``pairs``, ``ok``, ``stars``, ``psnr_db`` (the mean against
    the reference; None when none was measured), ``identical`` (every result the reference's),
    ``computed`` and ``nodes`` (node runs computed, of all)."""
    totals = {}
    for variant in comparison["variants"]:
        name = variant["name"]
        results = [pair["variants"][name] for pair in comparison["pairs"].values()]
        psnrs = [r["psnr_db"] for r in results if r["psnr_db"] is not None]
        computed = sum(len(r["computed"]) for r in results)
        totals[name] = {
            "pairs": len(results),
            "ok": sum(r["status"] == "ok" for r in results),
            "stars": sum(r["stars"] for r in results),
            "psnr_db": sum(psnrs) / len(psnrs) if psnrs else None,
            "identical": all(r["identical"] for r in results),
            "computed": computed,
            "nodes": computed + sum(len(r["cached"]) for r in results),
        }
    return totals


def ranked(comparison: dict[str, Any], figures: dict[str, dict[str, Any]]) -> list[str]:
    """The variants' names in the order of the comparison's ``rank``: ``given``; ``stars``,
    most first; ``psnr``, the reference first, then the closest to it (identical before any)."""
    names = [variant["name"] for variant in comparison["variants"]]
    rank = comparison.get("rank", "given")
    if rank == "stars":
        return sorted(names, key=lambda name: -figures[name]["stars"])
    if rank == "psnr":
        reference = comparison["reference"]

        def distance(name: str) -> tuple[int, float]:
            if name == reference:
                return (0, 0.0)
            if figures[name]["identical"]:
                return (1, 0.0)
            psnr = figures[name]["psnr_db"]
            return (3, 0.0) if psnr is None else (2, -psnr)

        return sorted(names, key=distance)
    return names


def psnr_text(name: str, figures: dict[str, Any], reference: str) -> str:
    if name == reference:
        return "reference"
    if figures["psnr_db"] is not None:
        return f"{figures['psnr_db']:.1f} dB"
    return "identical" if figures["identical"] else "-"


def _text(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value)
