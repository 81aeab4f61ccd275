"""``starfx compare``: pipeline variants over the same pairs with one shared cache.

Variants run one after the other, each into ``OUT/<variant>/`` exactly as ``starfx run`` would
write it; a node whose key an earlier variant already computed is a cache hit, so what the
variants share is computed once. ``OUT/compare.json`` then says, node by node, whether the key is
shared or differs and why (params, implementation, upstream nodes), and, pair by pair, how each
variant's result measures against the first variant's. ``OUT/compare.html`` shows it.

``compare.json``::

    variants   [{name, pipeline, folder}], the first is the reference
    nodes      {NODE: {key: "shared" | "differs", params_differ: [names],
                       param_values: {param: {variant: value}}, impl: {variant: stage/impl},
                       upstream_differs: [nodes], missing_in: [variants], why: [text],
                       keys: {pair: {variant: key}}}}
    pairs      {PAIR: {differing_nodes: [nodes],
                       variants: {VARIANT: {status, error, seconds, highlights,
                                            luminance_mean, luminance_max (V_S of Eq. 11),
                                            psnr_db, identical (against the reference),
                                            computed, cached (node names), image, display,
                                            manifest, sheet, previews (paths inside OUT)}}}}
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from starfx.engine.atomic import write_text
from starfx.engine.cache import Cache
from starfx.engine.imageio import read_image, upright, write_image
from starfx.engine.pairs import Pair
from starfx.engine.pipeline import Node, Pipeline, load_pipeline
from starfx.engine.planning import PairPlan, final_image_node
from starfx.engine.runner import RunOptions, run_shoot
from starfx.report.html import compare_page
from starfx.report.previews import node_previews
from starfx.report.sheet import sheet_path, write_contact_sheets
from starfx.stages._pixels import to_preview, to_unit

PREVIEWS_FOLDER = "previews"  # OUT/previews/PAIR/VARIANT/: what the page shows, copied
# Formats a browser shows; other results (TIFF, EXR) get an 8-bit PNG copy for the page.
_BROWSER_SUFFIXES = {".png", ".jpg", ".jpeg", ".webp", ".gif", ".bmp"}


@dataclass(frozen=True)
class Variant:
    name: str  # the pipeline file's stem, made unique: the name of its folder in OUT
    pipeline: Pipeline


@dataclass(frozen=True)
class VariantRun:
    variant: Variant
    plans: list[PairPlan]  # in the order of the pairs
    manifests: list[dict[str, Any]]
    unwritten: list[str]  # contact sheets that could not be written, one error each


def load_variants(pipelines: list[str], overrides: list[str]) -> list[Variant]:
    """Every pipeline loaded and checked (``--set`` applies to all) before any work starts."""
    variants: list[Variant] = []
    taken = {PREVIEWS_FOLDER, "demo-pair"}  # folders of OUT that are not variants
    for name_or_path in pipelines:
        pipeline = load_pipeline(name_or_path, overrides)
        stem = re.sub(r"[^\w.-]", "_", pipeline.path.stem).strip(".") or "variant"
        name, number = stem, 2
        while name in taken:
            name, number = f"{stem}-{number}", number + 1
        taken.add(name)
        final_image_node(pipeline)
        variants.append(Variant(name, pipeline))
    return variants


def run_variants(
    variants: list[Variant],
    pairs: list[Pair],
    cache: Cache,
    out_dir: Path,
    options: RunOptions,
) -> list[VariantRun]:
    """Each variant over every pair into ``OUT/<variant>/``, sharing ``cache``. Each is planned
    only when its turn comes, so the entries the variants before made are found."""
    runs = []
    for variant in variants:
        folder = out_dir / variant.name
        shoot = run_shoot(pairs, variant.pipeline, cache, folder, options)
        unwritten = write_contact_sheets(shoot.manifests, folder)
        runs.append(VariantRun(variant, shoot.plans, shoot.manifests, unwritten))
    return runs


def write_comparison(runs: list[VariantRun], out_dir: Path) -> dict[str, Any]:
    """Write ``OUT/compare.json`` and ``OUT/compare.html`` (with the previews it shows copied
    into ``OUT/previews/``); return the comparison."""
    nodes = _node_comparison(runs)
    comparison = {
        "variants": [
            {
                "name": run.variant.name,
                "pipeline": str(run.variant.pipeline.path),
                "folder": run.variant.name,
            }
            for run in runs
        ],
        "reference": runs[0].variant.name,
        "nodes": nodes,
        "pairs": {
            plan.pair.name: _pair_comparison(runs, index, nodes, out_dir)
            for index, plan in enumerate(runs[0].plans)
        },
    }
    write_text(out_dir / "compare.json", json.dumps(comparison, indent=1) + "\n")
    write_text(out_dir / "compare.html", compare_page(comparison))
    return comparison


def _node_comparison(runs: list[VariantRun]) -> dict[str, Any]:
    """Per node: its key shared by every variant on every pair, or differing, and why."""
    names = list(dict.fromkeys(name for run in runs for name in run.variant.pipeline.nodes))
    comparison: dict[str, Any] = {}
    for name in names:
        present = {
            run.variant.name: run.variant.pipeline.nodes[name]
            for run in runs
            if name in run.variant.pipeline.nodes
        }
        keys = {
            plan.pair.name: {
                run.variant.name: run.plans[index].keys[name]
                for run in runs
                if name in run.variant.pipeline.nodes
            }
            for index, plan in enumerate(runs[0].plans)
        }
        shared = len(present) == len(runs) and all(len(set(k.values())) == 1 for k in keys.values())
        param_names = list(dict.fromkeys(p for node in present.values() for p in node.params))
        params_differ = sorted(
            param
            for param in param_names
            if len({_canonical(node.params.get(param)) for node in present.values()}) > 1
        )
        impls = {variant: f"{node.stage}/{node.impl}" for variant, node in present.items()}
        sources = list(dict.fromkeys(s for node in present.values() for s in node.inputs.values()))
        comparison[name] = {
            "key": "shared" if shared else "differs",
            "params_differ": params_differ,
            "param_values": {
                param: {
                    variant: node.params[param]
                    for variant, node in present.items()
                    if param in node.params
                }
                for param in params_differ
            },
            "impl": impls,
            "upstream_differs": [
                source
                for source in sources
                if source in comparison and comparison[source]["key"] == "differs"
            ],
            "missing_in": [run.variant.name for run in runs if run.variant.name not in present],
            "keys": keys,
        }
        comparison[name]["why"] = _why(comparison[name], present) if not shared else []
    return comparison


def _why(node: dict[str, Any], present: dict[str, Node]) -> list[str]:
    """What makes a node's keys differ, for a person."""
    reasons = []
    if node["missing_in"]:
        reasons.append(f"not in {', '.join(node['missing_in'])}")
    by_impl: dict[str, list[str]] = {}
    for variant, impl in node["impl"].items():
        by_impl.setdefault(impl, []).append(variant)
    if len(by_impl) > 1:
        shown = (f"{impl} ({', '.join(variants)})" for impl, variants in by_impl.items())
        reasons.append("implementation " + " vs ".join(shown))
    if node["params_differ"]:
        reasons.append(f"params {', '.join(node['params_differ'])}")
    if len({_canonical(n.inputs) for n in present.values()}) > 1:
        reasons.append("wired to other inputs")
    if node["upstream_differs"]:
        reasons.append(f"upstream {', '.join(node['upstream_differs'])} differs")
    return reasons or ["a file named by its params differs in content"]


def _pair_comparison(
    runs: list[VariantRun], index: int, nodes: dict[str, Any], out_dir: Path
) -> dict[str, Any]:
    pair = runs[0].plans[index].pair
    differing = [
        name
        for name, node in nodes.items()
        if len(node["keys"][pair.name]) < len(runs)
        or len(set(node["keys"][pair.name].values())) > 1
    ]
    reference = _result_pixels(runs[0].manifests[index])
    variants = {}
    for run in runs:
        manifest = run.manifests[index]
        pixels = _result_pixels(manifest)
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
            "luminance_mean": float(np.mean(luminances)) if luminances else None,
            "luminance_max": float(np.max(luminances)) if luminances else None,
            **_difference(reference, pixels),
            "computed": [n for n, record in manifest["nodes"].items() if not record["cached"]],
            "cached": [n for n, record in manifest["nodes"].items() if record["cached"]],
            "image": _relative(Path(manifest["output"]["path"]), out_dir)
            if "output" in manifest
            else None,
            "display": _display_image(manifest, pixels, run.variant.name, out_dir),
            "manifest": _relative(folder / f"{pair.name}.json", out_dir),
            "sheet": _relative(sheet, out_dir) if sheet.is_file() else None,
            "previews": _copied_previews(manifest, differing, run.variant.name, out_dir),
        }
    return {"differing_nodes": differing, "variants": variants}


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
    """The previews of ``nodes`` copied to ``OUT/previews/PAIR/VARIANT/`` as PNG, so the page
    does not depend on the cache folder (which may be cleared, or on another disk)."""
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


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=str)
