"""The one walker of a pair's graph: which nodes are taken as they are (from the cache, or
memory), which must be computed, and why.

``starfx run``, its dry run, the in-memory API (and so the evaluations) and ``starfx tune``'s
previews all ask ``walk``; they differ only in what they hold and what they want.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

from starfx.engine.graph.pipeline import Pipeline

CACHED, COMPUTE, UNUSED = "cached", "compute", "unused"
MISSING = "missing"  # the reason of a node computed because nothing holds its outputs
RESULT_REBUILT = "cached, but its image is kept only as the result file: missing or another"


@dataclass(frozen=True)
class Verdict:
    verdict: str  # CACHED, COMPUTE or UNUSED (nothing asked for asks for it)
    reasons: tuple[str, ...] = ()

    @property
    def compute(self) -> bool:
        return self.verdict == COMPUTE


def walk(
    pipeline: Pipeline,
    held: Callable[[str], bool],
    wanted: Iterable[str] | None = None,
    read: Iterable[str] = (),
    damaged: Mapping[str, Sequence[str]] | None = None,
    rebuild: Iterable[str] = (),
    made_before: Mapping[str, str] | None = None,
) -> dict[str, Verdict]:
    """Every node's verdict, in graph order.

    ``held(name)``: whether the node's outputs are at hand (a cache entry, a memo). ``wanted``:
    the nodes asked for (None: all, as a run stores each); a node is computed when it is
    wanted, or an input of one computed, and nothing holds it. A ``damaged`` entry (node ->
    its problems) counts as held until it is read: by ``read`` (a run's records and warnings)
    or as an input of a node computed. ``rebuild``: nodes computed even when held (the result
    node, whose image only the result file keeps). ``made_before`` (node -> who): computed
    earlier by the same command, so held by then.
    """
    damaged = damaged or {}
    made_before = made_before or {}
    nodes = pipeline.nodes
    asked = set(nodes if wanted is None else wanted)
    read = set(read)
    rebuild = {name for name in rebuild if name in nodes}
    compute = set(rebuild)
    while True:
        missing = {name for name in asked if not held(name) and name not in made_before} - compute
        feeding = {
            source
            for name in compute | missing
            for source in nodes[name].inputs.values()
            if source in nodes
        }
        more = missing | (set(damaged) & (read | feeding) - compute)
        if not more and feeding <= asked:
            break
        compute |= more
        asked |= feeding
    verdicts = {}
    for name in nodes:
        if name in compute:
            verdicts[name] = Verdict(COMPUTE, _reasons(name, held, rebuild, damaged))
        elif name in made_before:
            verdicts[name] = Verdict(CACHED, (f"computed by {made_before[name]}",))
        elif name in asked:
            verdicts[name] = Verdict(CACHED)
        else:
            verdicts[name] = Verdict(UNUSED)
    return verdicts


def _reasons(
    name: str,
    held: Callable[[str], bool],
    rebuild: set[str],
    damaged: Mapping[str, Sequence[str]],
) -> tuple[str, ...]:
    if name in rebuild and held(name):
        return (RESULT_REBUILT,)
    if name in damaged:
        return (f"damaged: {'; '.join(damaged[name])}",)
    return (MISSING,)


def to_compute(verdicts: Mapping[str, Verdict]) -> list[str]:
    """The nodes to compute, in graph order."""
    return [name for name, verdict in verdicts.items() if verdict.compute]
