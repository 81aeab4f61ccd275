"""``starfx compare``: pipeline variants over the same pairs with one shared cache.

Variants run one after the other, each into ``OUT/<variant>/`` exactly as ``starfx run`` would
write it; a node whose key an earlier variant already computed is a cache hit, so what the
variants share is computed once. ``OUT/compare.json`` then says, node by node, whether the key is
shared or differs and why (params, implementation, upstream nodes), and, pair by pair, how each
variant's result measures against the first variant's. ``OUT/compare.html`` shows it.

``compare.json``::

    variants   [{name, pipeline, overrides, changes (NODE.PARAM=VALUE against the reference),
                folder}], the first is the reference
    rank       the order the tables list the variants in: given, stars or psnr
    nodes      {NODE: {key: "shared" | "differs", params_differ: [names],
                       param_values: {param: {variant: value}}, impl: {variant: stage/impl},
                       upstream_differs: [nodes], missing_in: [variants], why: [text],
                       keys: {pair: {variant: key}}}}
    pairs      {PAIR: {differing_nodes: [nodes], overrides (what its overrides file decides,
                       or null), original (the base photo, inside OUT), size ([width,
                       height] of the results),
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

import itertools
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
from starfx.engine.shoot.pairs import COMPARISON, Pair
from starfx.engine.store.atomic import write_text
from starfx.engine.store.cache import Cache
from starfx.errors import ConfigError
from starfx.report.html import compare_page
from starfx.report.pair_views import PREVIEWS_FOLDER, pair_comparison
from starfx.report.ranking import psnr_text, ranked, variant_changes, variant_totals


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


def load_variants(
    pipelines: list[str], overrides: list[str], vary: list[str] = ()
) -> list[Variant]:
    """Every pipeline loaded and checked (``--set`` applies to all) before any work starts.

    A pipeline is a path or shipped name, or a variant written inline,
    ``NAME=PIPELINE+NODE.PARAM=VALUE+...``: that pipeline with those overrides, named NAME.
    With ``vary`` (``NODE.PARAM=V1,V2,...`` each), the first pipeline gives one variant per
    value (per combination of values, of several), named ``PARAM=V``; the others follow.
    """
    variants: list[Variant] = []
    taken = {PREVIEWS_FOLDER, "demo-pair"}  # folders of OUT that are not variants
    specs: list[tuple[str | None, str, list[str], tuple[str, ...]]] = []
    for number, spec in enumerate(pipelines):
        given_name, name_or_path, own = _inline_variant(spec)
        if number == 0 and vary:
            for name, varied in _varied(vary):
                specs.append((name, name_or_path, own, varied))
        else:
            specs.append((given_name, name_or_path, own, ()))
    for given_name, name_or_path, own, varied in specs:
        try:
            pipeline = load_pipeline(name_or_path, [*overrides, *own, *varied])
        except ConfigError as error:
            raise ConfigError(_said_as_vary(str(error), varied, vary)) from None
        stem = given_name or pipeline.path.stem
        stem = re.sub(r"[^\w.=,-]", "_", stem).strip(".") or "variant"
        name, number = stem, 2
        while name in taken:
            name, number = f"{stem}-{number}", number + 1
        taken.add(name)
        final_image_node(pipeline)
        variants.append(Variant(name, pipeline, (*own, *varied)))
    return variants


def _varied(vary: list[str]) -> list[tuple[str, tuple[str, ...]]]:
    """Each combination of the ``--vary`` values: its name (``PARAM=V,...``) and its
    overrides (``NODE.PARAM=V``, as ``--set`` takes them)."""
    axes = []
    for spec in vary:
        target, equals, text = spec.partition("=")
        node, dot, param = target.strip().partition(".")
        values = [value.strip() for value in _split_values(text)]
        if not equals or not dot or not node or not param or not all(values):
            raise ConfigError(f"--vary {spec}: expected NODE.PARAM=V1,V2,... (YAML values)")
        axes.append([(f"{param}={value}", f"{node}.{param}={value}") for value in values])
    return [
        (",".join(name for name, _ in combination), tuple(o for _, o in combination))
        for combination in itertools.product(*axes)
    ]


def _split_values(text: str) -> list[str]:
    """``1,1.5,[2, 3]`` as ``["1", "1.5", "[2, 3]"]``: split at the commas outside brackets
    and quotes."""
    values, current, depth, quote = [], "", 0, ""
    for char in text:
        if quote:
            quote = "" if char == quote else quote
        elif char in "\"'":
            quote = char
        elif char in "[{":
            depth += 1
        elif char in "]}":
            depth -= 1
        elif char == "," and depth == 0:
            values.append(current)
            current = ""
            continue
        current += char
    return [*values, current]


def _said_as_vary(message: str, varied: tuple[str, ...], vary: list[str]) -> str:
    """A pipeline's error about a ``--vary`` value, naming the ``--vary`` it came from."""
    for override, spec in zip(varied, vary, strict=True):
        if message.startswith(f"--set {override}:"):
            value = override.partition("=")[2]
            return f"--vary {spec}: value {value}:" + message.removeprefix(f"--set {override}:")
    return message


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
            runs.append(VariantRun(variant, shoot.plans, shoot.manifests, shoot.unwritten))
    return runs


def summary_table(comparison: dict[str, Any]) -> str:
    """The terminal's view of a comparison: per variant, in the order of its ``rank``, pairs
    rendered, stars, node runs computed and the params it changes from the reference; the mean
    PSNR against the reference only when ranked by it."""
    figures = variant_totals(comparison)
    by_psnr = comparison.get("rank") == "psnr"
    header = ("variant", "pairs ok", "stars", *(("PSNR",) if by_psnr else ()), "computed")
    rows = [(*header, "changes")]
    for name in ranked(comparison, figures):
        shown = figures[name]
        psnr = (psnr_text(name, shown, comparison["reference"]),) if by_psnr else ()
        changes = next(v["changes"] for v in comparison["variants"] if v["name"] == name)
        rows.append(
            (
                name,
                f"{shown['ok']}/{shown['pairs']}",
                str(shown["stars"]),
                *psnr,
                f"{shown['computed']} of {shown['nodes']}",
                " ".join(changes) or ("reference" if name == comparison["reference"] else "-"),
            )
        )
    widths = [max(len(row[column]) for row in rows) for column in range(len(rows[0]))]
    return "".join(
        "  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True)).rstrip()
        + "\n"
        for row in rows
    )


def write_comparison(runs: list[VariantRun], out_dir: Path, rank: str = "given") -> dict[str, Any]:
    """Write ``OUT/compare.json`` and ``OUT/compare.html`` (with the previews it shows copied
    into ``OUT/previews/``), the variants listed in the order ``rank`` says; return the
    comparison."""
    nodes = _node_comparison(runs)
    reference = runs[0].variant.name
    comparison = {
        "variants": [
            {
                "name": run.variant.name,
                "pipeline": str(run.variant.pipeline.path),
                "overrides": list(run.variant.overrides),
                "changes": variant_changes(nodes, run.variant.name, reference),
                "folder": run.variant.name,
            }
            for run in runs
        ],
        "reference": reference,
        "rank": rank,
        "nodes": nodes,
        "pairs": {
            plan.pair.name: pair_comparison(runs, index, nodes, out_dir)
            for index, plan in enumerate(runs[0].plans)
        },
    }
    write_text(out_dir / COMPARISON, json.dumps(comparison, indent=1) + "\n")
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
