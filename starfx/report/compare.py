"""``starfx compare``: pipeline variants over the same pairs with one shared cache.

Variants run one after the other, each into ``OUT/<variant>/`` exactly as ``starfx run`` would
write it; a node whose key an earlier variant already computed is a cache hit, so what the
variants share is computed once. ``OUT/compare.json`` then says, node by node, whether the key is
shared or differs and why (params, implementation, upstream nodes), and, pair by pair, how each
variant's result measures against the first variant's. ``OUT/compare.html`` shows it.

``compare.json``::

    variants   [{name, pipeline, overrides, folder}], the first is the reference
    nodes      {NODE: {key: "shared" | "differs", params_differ: [names],
                       param_values: {param: {variant: value}}, impl: {variant: stage/impl},
                       upstream_differs: [nodes], missing_in: [variants], why: [text],
                       keys: {pair: {variant: key}}}}
    pairs      {PAIR: {differing_nodes: [nodes], overrides (what its overrides file decides,
                       or null), original (the base photo, inside OUT),
                       stars: [{x, y, variants: {VARIANT: {luminance, color_class, disparity}
                                                 | {rejected} | {missing}}}],
                       variants: {VARIANT: {status, error, seconds, highlights, stars,
                                            luminance_mean, luminance_max (V_S of Eq. 11),
                                            psnr_db, identical (against the reference),
                                            difference {path, largest} (a heat map),
                                            computed, cached (node names), image, display,
                                            manifest, sheet, previews (paths inside OUT)}}}}
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from tqdm import tqdm

from starfx.engine.graph.nodes import Node
from starfx.engine.graph.pipeline import Pipeline, load_pipeline
from starfx.engine.run.planning import PairPlan, final_image_node
from starfx.engine.run.runner import RunOptions, run_shoot
from starfx.engine.shoot.pairs import Pair
from starfx.engine.store.atomic import write_text
from starfx.engine.store.cache import Cache
from starfx.report.html import compare_page
from starfx.report.pair_views import PREVIEWS_FOLDER, pair_comparison
from starfx.report.sheet import write_contact_sheets


@dataclass(frozen=True)
class Variant:
    name: str  # the pipeline file's stem (or its inline name), made unique: its folder in OUT
    pipeline: Pipeline
    overrides: tuple[str, ...] = ()  # of an inline variant: NODE.PARAM=VALUE on its pipeline


@dataclass(frozen=True)
class VariantRun:
    variant: Variant
    plans: list[PairPlan]  # in the order of the pairs
    manifests: list[dict[str, Any]]
    unwritten: list[str]  # contact sheets that could not be written, one error each


def load_variants(pipelines: list[str], overrides: list[str]) -> list[Variant]:
    """Every pipeline loaded and checked (``--set`` applies to all) before any work starts.

    A pipeline is a path or shipped name, or a variant written inline,
    ``NAME=PIPELINE+NODE.PARAM=VALUE+...``: that pipeline with those overrides, named NAME.
    """
    variants: list[Variant] = []
    taken = {PREVIEWS_FOLDER, "demo-pair"}  # folders of OUT that are not variants
    for spec in pipelines:
        given_name, name_or_path, own = _inline_variant(spec)
        pipeline = load_pipeline(name_or_path, [*overrides, *own])
        stem = given_name or pipeline.path.stem
        stem = re.sub(r"[^\w.-]", "_", stem).strip(".") or "variant"
        name, number = stem, 2
        while name in taken:
            name, number = f"{stem}-{number}", number + 1
        taken.add(name)
        final_image_node(pipeline)
        variants.append(Variant(name, pipeline, tuple(own)))
    return variants


_INLINE = re.compile(r"(?P<name>[\w.-]+)=(?P<rest>.+)")
_OVERRIDE_START = re.compile(r"\+(?=[\w-]+\.[\w.-]+=)")  # "+NODE.PARAM=" begins an override


def _inline_variant(spec: str) -> tuple[str | None, str, list[str]]:
    """(name, pipeline, overrides) of ``NAME=PIPELINE+NODE.PARAM=VALUE+...``; a spec that is
    a file, or is not of that form, is (None, spec, [])."""
    inline = _INLINE.fullmatch(spec)
    if inline is None or Path(spec).is_file():
        return None, spec, []
    pipeline, *overrides = _OVERRIDE_START.split(inline["rest"])
    return inline["name"], pipeline, overrides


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
    total = len(variants) * len(pairs)
    with tqdm(total=total, unit="pair", disable=not options.progress, desc="compare") as bar:
        for variant in variants:
            bar.set_description(f"compare {variant.name}")
            folder = out_dir / variant.name
            shoot = run_shoot(
                pairs, variant.pipeline, cache, folder, replace(options, progress_bar=bar)
            )
            unwritten = write_contact_sheets(shoot.manifests, folder) if options.sheets else []
            runs.append(VariantRun(variant, shoot.plans, shoot.manifests, unwritten))
    return runs


def summary_table(comparison: dict[str, Any]) -> str:
    """The terminal's view of a comparison: per variant, pairs rendered, stars, their V_S
    (mean of the pairs' means, largest), mean PSNR against the reference, nodes computed."""
    header = ("variant", "pairs ok", "stars", "V_S mean", "V_S max", "PSNR", "computed")
    rows = [header]
    for variant in comparison["variants"]:
        name = variant["name"]
        results = [pair["variants"][name] for pair in comparison["pairs"].values()]
        means = [r["luminance_mean"] for r in results if r["luminance_mean"] is not None]
        maxima = [r["luminance_max"] for r in results if r["luminance_max"] is not None]
        psnrs = [r["psnr_db"] for r in results if r["psnr_db"] is not None]
        if name == comparison["reference"]:
            psnr = "reference"
        elif psnrs:
            psnr = f"{sum(psnrs) / len(psnrs):.1f} dB"
        else:
            psnr = "identical" if all(r["identical"] for r in results) else "-"
        computed = sum(len(r["computed"]) for r in results)
        nodes = computed + sum(len(r["cached"]) for r in results)
        rows.append(
            (
                name,
                f"{sum(r['status'] == 'ok' for r in results)}/{len(results)}",
                str(sum(r["stars"] for r in results)),
                f"{sum(means) / len(means):.3g}" if means else "-",
                f"{max(maxima):.3g}" if maxima else "-",
                psnr,
                f"{computed} of {nodes}",
            )
        )
    widths = [max(len(row[column]) for row in rows) for column in range(len(header))]
    return "".join(
        "  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True)).rstrip()
        + "\n"
        for row in rows
    )


def write_comparison(runs: list[VariantRun], out_dir: Path) -> dict[str, Any]:
    """Write ``OUT/compare.json`` and ``OUT/compare.html`` (with the previews it shows copied
    into ``OUT/previews/``); return the comparison."""
    nodes = _node_comparison(runs)
    comparison = {
        "variants": [
            {
                "name": run.variant.name,
                "pipeline": str(run.variant.pipeline.path),
                "overrides": list(run.variant.overrides),
                "folder": run.variant.name,
            }
            for run in runs
        ],
        "reference": runs[0].variant.name,
        "nodes": nodes,
        "pairs": {
            plan.pair.name: pair_comparison(runs, index, nodes, out_dir)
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


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=str)
