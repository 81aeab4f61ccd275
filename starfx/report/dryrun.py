"""``starfx run -n``: per pair and node, whether a run would take it from the cache or compute
it, and why, before anything is computed or written."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from starfx.engine.graph.overrides import overrides_notice
from starfx.engine.graph.pipeline import Pipeline
from starfx.engine.run.execution import previous_manifest
from starfx.engine.run.planning import (
    PairFiles,
    PairPlan,
    final_image_node,
    node_identity,
    read_nodes,
    result_node,
)
from starfx.engine.run.results import result_file
from starfx.engine.run.walk import MISSING, RESULT_REBUILT, walk
from starfx.engine.store.cache import Cache
from starfx.report.inspection import change_reasons

CACHED, COMPUTE = "cached", "would compute"
DEFAULT_FILES = PairFiles()  # a run's result files without --format, --name or --quality


def dry_run_pair(
    plan: PairPlan,
    cache: Cache,
    out_dir: Path,
    made_before: dict[str, str] | None = None,
    files: PairFiles = DEFAULT_FILES,
) -> dict:
    """The verdict of every node of the pair's run (its result file as ``files`` names and
    writes it), as ``run_pairs`` would reach it: the run's own walker (``walk``) told what the
    run would find. That is the cache's entries, those of them damaged (a run reads the
    records and warnings of ``read_nodes``, the final image when the result file is not the
    one already written, and the inputs of every node computed), and whether the result file
    is current (the cache does not keep the result node's image). A key in ``made_before``
    (key -> who) is one an earlier run of the same command computes first: cached by then.
    """
    if plan.error is not None:
        return {"pair": plan.pair.name, "error": plan.error, "nodes": {}}
    pipeline = plan.pipeline
    made_before = made_before or {}
    earlier = {
        name: made_before[plan.keys[name]]
        for name in pipeline.nodes
        if plan.keys[name] in made_before
    }
    entries = {
        name: None if name in earlier else cache.get(plan.keys[name]) for name in pipeline.nodes
    }
    damaged = {
        name: problems
        for name, entry in entries.items()
        if entry is not None and (problems := entry.problems())
    }
    previous = previous_manifest(out_dir, plan.pair)
    final = final_image_node(pipeline)
    read = set(read_nodes(pipeline))
    result = result_file(out_dir, plan.pair, files, plan.keys[final], previous, cache.root)
    result_current = result.current
    if not result_current:
        read.add(final)
    rebuild = [] if result_current else [result_node(pipeline)]
    verdicts = walk(
        pipeline, lambda name: entries[name] is not None, None, read, damaged, rebuild, earlier
    )
    manifest = {
        "pair": plan.pair.name,
        "nodes": {
            name: {
                **node_identity(node, plan.keys),
                "cached": not verdicts[name].compute,
                **(
                    {"rebuilt": RESULT_REBUILT}
                    if verdicts[name].reasons == (RESULT_REBUILT,)
                    else {}
                ),
            }
            for name, node in pipeline.nodes.items()
        },
        "previous": {"nodes": previous.get("nodes") or {}},
        "overrides": plan.overrides.record() if plan.overrides else None,
    }
    changes = change_reasons(manifest)
    nodes = {}
    for name, verdict in verdicts.items():
        reasons = list(verdict.reasons)
        if reasons == [MISSING]:
            reasons = changes.get(name, reasons)
        nodes[name] = {"verdict": COMPUTE if verdict.compute else CACHED, "reasons": reasons}
    notice = overrides_notice(manifest["overrides"])
    return {"pair": plan.pair.name, "nodes": nodes, **({"overrides": notice} if notice else {})}


def dry_run(
    plans: list[PairPlan],
    pipeline: Pipeline,
    cache: Cache,
    out_dir: Path,
    files: PairFiles = DEFAULT_FILES,
) -> dict:
    """Every pair's verdicts and the totals."""
    pairs = [dry_run_pair(plan, cache, out_dir, None, files) for plan in plans]
    return {
        "pipeline": str(pipeline.path),
        "out": str(out_dir),
        "pairs": pairs,
        "total": _total(pairs),
    }


def dry_run_variants(
    variants: list[tuple[str, Pipeline, list[PairPlan]]],
    cache: Cache,
    out_dir: Path,
    files: PairFiles = DEFAULT_FILES,
) -> dict:
    """``compare -n``: each variant's verdicts in ``OUT/<variant>/``, in the order the variants
    run, a node an earlier variant computes counted as cached for the later ones."""
    made_before: dict[str, str] = {}
    documents = []
    for name, pipeline, plans in variants:
        pairs = []
        for plan in plans:
            pair = dry_run_pair(plan, cache, out_dir / name, made_before, files)
            pairs.append({**pair, "variant": name})
            for node, verdict in pair["nodes"].items():
                if verdict["verdict"] == COMPUTE:
                    made_before.setdefault(plan.keys[node], f"variant {name}")
        documents.append({"variant": name, "pipeline": str(pipeline.path), "pairs": pairs})
    every = [pair for document in documents for pair in document["pairs"]]
    return {"out": str(out_dir), "variants": documents, "pairs": every, "total": _total(every)}


def _total(pairs: list[dict]) -> dict[str, int]:
    verdicts = [node["verdict"] for pair in pairs for node in pair["nodes"].values()]
    return {
        "pairs": len(pairs),
        "would_fail": sum("error" in pair for pair in pairs),
        "would_compute": verdicts.count(COMPUTE),
        "cached": verdicts.count(CACHED),
    }


def format_dry_run(document: dict[str, Any]) -> str:
    """One line per pair and node, the reasons indented below, and a total."""
    lines = []
    for pair in document["pairs"]:
        where = f"{pair['variant']}/{pair['pair']}" if "variant" in pair else pair["pair"]
        if "error" in pair:
            lines.append(f"{where}  would fail: {pair['error']}")
        if "overrides" in pair:
            lines.append(f"{where}  {pair['overrides']}")
        for name, node in pair["nodes"].items():
            lines.append(f"{where}  {name:<12} {node['verdict']}")
            lines.extend(f"    {reason}" for reason in node["reasons"])
    total = document["total"]
    lines.append(
        f"dry run: {total['pairs']} pairs ({total['would_fail']} would fail),"
        f" {total['would_compute']} nodes would compute,"
        f" {total['cached']} cached; nothing computed or written"
    )
    return "\n".join(lines) + "\n"
