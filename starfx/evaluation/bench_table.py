"""The rows of ``starfx eval bench``, their ratios, its tables and its targets.

``starfx.evaluation.bench`` measures the figures; here each becomes a row (``Figure``: the
median of its runs), related to the reference and the cold run it is compared with, and
printed with the per-node table and the targets of the issues it answers.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass, field
from typing import Any

WARM_CHANGE = "render.strength=1.5"  # a render param off its default: only render recomputes


@dataclass
class Figure:
    figure: str
    size: str
    pairs: int
    seconds: float  # median over the repeats
    runs: list[float]
    peak_rss_mb: float  # largest over the repeats
    x_reference: float | None = None  # seconds per pair / the reference's at the same size
    x_cold: float | None = None  # seconds / its cold run's
    detail: dict[str, Any] = field(default_factory=dict)

    @property
    def per_pair(self) -> float:
        return self.seconds / self.pairs


def median_figure(name: str, size: tuple[int, int], results: list[dict]) -> Figure:
    """The row of a figure's runs: their median, with the detail of the median run."""
    runs = [r["seconds"] for r in results]
    middle = min(results, key=lambda r: abs(r["seconds"] - statistics.median(runs)))
    detail = {k: v for k, v in middle.items() if k not in ("seconds", "pairs", "peak_rss_bytes")}
    if "nodes" in results[0]:
        detail["nodes"] = {
            node: statistics.median(r["nodes"][node] for r in results) for node in middle["nodes"]
        }
    return Figure(
        figure=name,
        size=f"{size[0]}x{size[1]}",
        pairs=results[0]["pairs"],
        seconds=statistics.median(runs),
        runs=runs,
        peak_rss_mb=max(r["peak_rss_bytes"] for r in results) / 2**20,
        detail=detail,
    )


STARTUP = "process start (import starfx.cli)"
REFERENCE = "naive paper pipeline (reference)"
COLD = "default pipeline, cold"
CACHED = "fully cached rerun"
WARM = f"warm rerun ({WARM_CHANGE})"
CLI_REFERENCE = "reference, as a process"
CLI_COLD = "starfx run, cold (process, sheets)"
CLI_CACHED = "starfx run, fully cached (process)"
CLI_WARM = "starfx run, warm (process)"
VERSION = "starfx --version (process)"
TUNE = "starfx tune, preview after a slider change"
SHOOT_REFERENCE = "reference, a JPEG pair of the shoot"
SHOOT_COLD = "shoot run, cold (process, sheets)"
SHOOT_CACHED = "shoot run, fully cached (process)"
SHOOT_WARM = f"shoot run, warm ({WARM_CHANGE})"

# A row: the rows at its size that its x ref and x cold are of.
RELATED = {
    REFERENCE: (REFERENCE, None),
    COLD: (REFERENCE, None),
    CACHED: (REFERENCE, COLD),
    WARM: (REFERENCE, COLD),
    CLI_COLD: (CLI_REFERENCE, None),
    CLI_CACHED: (CLI_REFERENCE, CLI_COLD),
    CLI_WARM: (CLI_REFERENCE, CLI_COLD),
    SHOOT_REFERENCE: (SHOOT_REFERENCE, None),
    SHOOT_COLD: (SHOOT_REFERENCE, None),
    SHOOT_CACHED: (SHOOT_REFERENCE, SHOOT_COLD),
    SHOOT_WARM: (SHOOT_REFERENCE, SHOOT_COLD),
}


def png_name(writer: str, cores: int) -> str:
    return f"PNG write, {'OpenImageIO (libpng)' if writer == 'oiio' else 'starfx'}, {cores} core"


def batch_name(batch: int, jobs: int) -> str:
    return f"batch of {batch}, -j {jobs}"


def relate(figures: list[Figure]) -> None:
    """Each row's x ref (its seconds per pair over its reference's) and x cold (its seconds
    over its cold run's), as ``RELATED`` says; a batch is of the reference at its size."""
    by_name = {(f.figure, f.size): f for f in figures}
    for f in figures:
        reference, cold = RELATED.get(f.figure, (None, None))
        if f.figure.startswith("batch"):
            reference = REFERENCE
        if reference is not None:
            f.x_reference = f.per_pair / by_name[(reference, f.size)].per_pair
        if cold is not None:
            f.x_cold = f.seconds / by_name[(cold, f.size)].seconds


def _ratio(value: float | None) -> str:
    return "" if value is None else f"{value:.3f}"


def table(figures: list[Figure]) -> str:
    lines = [
        f"{'figure':40} {'size':>9} {'pairs':>5} {'seconds':>8} {'s/pair':>7}"
        f" {'x ref':>6} {'x cold':>6} {'peak RSS MB':>11}"
    ]
    for f in figures:
        lines.append(
            f"{f.figure:40} {f.size:>9} {f.pairs:>5} {f.seconds:8.3f} {f.per_pair:7.3f}"
            f" {_ratio(f.x_reference):>6} {_ratio(f.x_cold):>6} {f.peak_rss_mb:11.0f}"
        )
    return "\n".join(lines)


def node_table(figures: list[Figure]) -> str:
    """Where a cold run's seconds go, per node (each node's compute and cache write): the
    engine's cold run of one pair at each size (its total the whole run's), and the shoot's
    median pair (each pair in a worker of its own; its total that pair's own seconds)."""
    columns = [f for f in figures if f.figure == COLD]
    columns += [f for f in figures if f.figure == SHOOT_COLD]
    headers = [f.size if f.figure == COLD else f"shoot {f.size}" for f in columns]
    widths = [max(11, len(header) + 2) for header in headers]
    nodes = list(columns[0].detail["nodes"])
    rows: list[tuple[str, list[float | None]]] = [
        ("plan (hash the pair's files)", [f.detail.get("plan_seconds") for f in columns])
    ]
    rows += [(node, [f.detail["nodes"][node] for f in columns]) for node in nodes]
    rows.append(
        (
            "decode, result, manifest",
            [f.detail["pair_seconds"] - sum(f.detail["nodes"].values()) for f in columns],
        )
    )
    totals = [f.seconds if f.figure == COLD else f.detail["pair_seconds"] for f in columns]
    rows.append(("total", totals))
    header = "".join(f"{h:>{w}}" for h, w in zip(headers, widths, strict=True))
    lines = ["cold run, per node (s)".ljust(40) + header]
    for name, values in rows:
        cells = [
            f"{'':>{w}}" if v is None else f"{v:{w}.3f}"
            for v, w in zip(values, widths, strict=True)
        ]
        lines.append(f"{name:40}" + "".join(cells))
    return "\n".join(lines)


def targets(figures: list[Figure]) -> list[dict[str, Any]]:
    """The issues' targets against the full run's figures."""
    by_name = {(f.figure, f.size): f for f in figures}
    small, large = (f.size for f in figures if f.figure == COLD)
    cold, cached, warm = (by_name[(name, small)] for name in (COLD, CACHED, WARM))
    large_cold = by_name[(COLD, large)]
    serial, parallel = (f for f in figures if f.figure.startswith("batch"))
    speedup = serial.seconds / parallel.seconds
    return [
        _target(
            f"cold {small} <= 0.25 x reference",
            f"{cold.x_reference:.3f} x ({cold.seconds:.2f} s)",
            cold.x_reference <= 0.25,
        ),
        _target(
            "warm rerun <= 0.05 x cold",
            f"{warm.x_cold:.3f} x ({warm.seconds:.3f} s)",
            warm.x_cold <= 0.05,
        ),
        _target(
            "fully cached <= 0.1 s per pair", f"{cached.per_pair:.3f} s", cached.per_pair <= 0.1
        ),
        _target(
            f"cold {large} <= 4 s, peak RSS <= 2.5 GB",
            f"{large_cold.seconds:.2f} s, {large_cold.peak_rss_mb / 1024:.2f} GB",
            large_cold.seconds <= 4.0 and large_cold.peak_rss_mb <= 2.5 * 1024,
        ),
        _target("batch -j 2 vs -j 1 >= 1.7 x throughput", f"{speedup:.3f} x", speedup >= 1.7),
        *cli_targets(figures),
        *shoot_targets(figures),
    ]


def _target(target: str, measured: str, met: bool) -> dict[str, Any]:
    return {"target": target, "measured": measured, "met": met}


def cli_targets(figures: list[Figure]) -> list[dict[str, Any]]:
    """The targets of the user's wall clock and of the cache's footprint."""
    by_name = {(f.figure, f.size): f for f in figures}
    small = next(f.size for f in figures if f.figure == CLI_COLD)
    cold, warm, version = (by_name[(name, small)] for name in (CLI_COLD, CLI_WARM, VERSION))
    tune = next(f for f in figures if f.figure == TUNE)
    engine_cold = by_name[(COLD, small)]
    footprint = engine_cold.detail["cache_bytes"] / engine_cold.detail["input_bytes"]
    return [
        _target(
            f"CLI cold {small} <= 0.25 x reference process",
            f"{cold.x_reference:.3f} x ({cold.seconds:.2f} s)",
            cold.x_reference <= 0.25,
        ),
        _target(
            f"CLI warm {small} <= 0.07 x reference process",
            f"{warm.x_reference:.3f} x ({warm.seconds:.2f} s)",
            warm.x_reference <= 0.07,
        ),
        _target("starfx --version <= 0.15 s", f"{version.seconds:.3f} s", version.seconds <= 0.15),
        _target(
            "tune preview after a change <= 150 ms",
            f"{1000 * tune.seconds:.0f} ms (slowest {1000 * tune.detail['slowest']:.0f})",
            tune.seconds <= 0.15,
        ),
        _target(
            f"cache of a {small} pair <= 3 x its files",
            f"{footprint:.2f} x ({engine_cold.detail['cache_bytes'] / 2**20:.1f} MB)",
            footprint <= 3.0,
        ),
    ]


def shoot_targets(figures: list[Figure]) -> list[dict[str, Any]]:
    """The shoot's targets: whole ``starfx run`` processes at the default ``-j`` against the
    naive pipeline on one of its pairs, timed in the same bench."""
    by_name = {f.figure: f for f in figures}
    reference, cold, cached, warm = (
        by_name[name] for name in (SHOOT_REFERENCE, SHOOT_COLD, SHOOT_CACHED, SHOOT_WARM)
    )
    whole_cached = cached.seconds / reference.seconds
    cache, jpegs = cold.detail["cache_bytes"], cold.detail["input_bytes"]
    peak = max(f.peak_rss_mb for f in (cold, cached, warm))
    return [
        _target(
            "shoot cold <= 0.015 x reference per pair",
            f"{cold.x_reference:.4f} x ({cold.per_pair:.2f} s)",
            cold.x_reference <= 0.015,
        ),
        _target(
            "shoot warm <= 0.006 x reference per pair",
            f"{warm.x_reference:.4f} x ({warm.per_pair:.2f} s)",
            warm.x_reference <= 0.006,
        ),
        _target(
            "fully cached shoot <= 0.005 x a ref pair",
            f"{whole_cached:.4f} x ({cached.seconds:.2f} s)",
            whole_cached <= 0.005,
        ),
        _target(
            "shoot's cache <= 1 x its JPEG bytes",
            f"{cache / jpegs:.2f} x ({cache / 2**20:.1f}/{jpegs / 2**20:.1f} MB)",
            cache <= jpegs,
        ),
        _target(
            f"shoot peak RSS <= 1.5 GB at -j {cold.detail['jobs']}",
            f"{peak / 1024:.2f} GB",
            peak <= 1.5 * 1024,
        ),
    ]
