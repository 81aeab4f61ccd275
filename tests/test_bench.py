"""``starfx eval bench --quick``: every figure measured for real, in its table and its JSON.

Timings depend on the machine, so nothing here asserts how fast anything is: only that each
figure was measured, is a positive number, and that its ratios are the ratios of its numbers.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import statistics

import pytest

from starfx.cli import main
from starfx.evaluation import bench

pytestmark = pytest.mark.slow  # deselected by default; CI runs them


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory) -> tuple[dict, str]:
    """The JSON and the printed table of one quick bench."""
    folder = tmp_path_factory.mktemp("bench")
    path = folder / "bench.json"
    arguments = ["eval", "bench", "--quick", "--work", str(folder / "work"), "--json", str(path)]
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main(arguments) == 0
    return json.loads(path.read_text()), printed.getvalue()


@pytest.fixture(scope="module")
def quick_bench(quick_run) -> dict:
    return quick_run[0]


def _positive(value) -> bool:
    return isinstance(value, float) and math.isfinite(value) and value > 0


def test_every_figure_is_measured(quick_bench):
    names = {(figure["figure"], figure["size"]) for figure in quick_bench["figures"]}
    for width, height in bench.QUICK_SIZES:
        size = f"{width}x{height}"
        for name in (bench.REFERENCE, bench.COLD, bench.CACHED, bench.WARM):
            assert (name, size) in names
    for jobs in (1, 2):
        batch = bench.batch_name(bench.QUICK_BATCH_PAIRS, jobs)
        assert (batch, "{}x{}".format(*bench.QUICK_SIZES[0])) in names
    for figure in quick_bench["figures"]:
        assert _positive(figure["seconds"]) and _positive(figure["peak_rss_mb"]), figure
        assert all(_positive(run) for run in figure["runs"])


def test_ratios_are_the_ratios_of_the_figures(quick_bench):
    figures = {(f["figure"], f["size"]): f for f in quick_bench["figures"]}
    for width, height in bench.QUICK_SIZES:
        size = f"{width}x{height}"
        reference, cold, warm = (
            figures[(name, size)] for name in (bench.REFERENCE, bench.COLD, bench.WARM)
        )
        assert cold["x_reference"] == pytest.approx(cold["seconds"] / reference["seconds"])
        assert warm["x_cold"] == pytest.approx(warm["seconds"] / cold["seconds"])
        assert set(cold["detail"]["nodes"]) >= {"features", "disparity", "filtering", "render"}
        assert all(_positive(seconds) for seconds in cold["detail"]["nodes"].values())


def test_reruns_compute_only_what_changed(quick_bench):
    figures = {(f["figure"], f["size"]): f for f in quick_bench["figures"]}
    size = "{}x{}".format(*bench.QUICK_SIZES[0])
    assert figures[(bench.CACHED, size)]["detail"]["computed"] == []
    assert figures[(bench.WARM, size)]["detail"]["computed"] == ["render"]
    assert len(figures[(bench.COLD, size)]["detail"]["computed"]) == 8


def test_the_table_is_printed(quick_run):
    document, printed = quick_run
    for figure in document["figures"]:
        assert f"{figure['figure']:40} {figure['size']:>9}" in printed
    assert "cold run, per node" in printed


def test_the_cli_figures_are_whole_processes_against_the_reference_process(quick_bench):
    figures = {(f["figure"], f["size"]): f for f in quick_bench["figures"]}
    size = "{}x{}".format(*bench.QUICK_SIZES[0])
    reference = figures[(bench.CLI_REFERENCE, size)]
    cold = figures[(bench.CLI_COLD, size)]
    for name in (bench.CLI_COLD, bench.CLI_CACHED, bench.CLI_WARM):
        figure = figures[(name, size)]
        assert figure["x_reference"] == pytest.approx(figure["seconds"] / reference["seconds"])
    assert figures[(bench.CLI_WARM, size)]["x_cold"] == pytest.approx(
        figures[(bench.CLI_WARM, size)]["seconds"] / cold["seconds"]
    )
    assert _positive(figures[(bench.VERSION, size)]["seconds"])
    for writer in ("oiio", "starfx"):
        for cores in (1, 2):
            assert figures[(bench.png_name(writer, cores), size)]["detail"]["bytes"] > 0


def test_the_cache_footprint_and_its_target_are_reported(quick_bench):
    figures = {(f["figure"], f["size"]): f for f in quick_bench["figures"]}
    size = "{}x{}".format(*bench.QUICK_SIZES[0])
    detail = figures[(bench.COLD, size)]["detail"]
    assert detail["cache_bytes"] > detail["input_bytes"] > 0
    footprint = next(t for t in quick_bench["targets"] if t["target"].startswith("cache of"))
    assert f"{detail['cache_bytes'] / detail['input_bytes']:.2f} x" in footprint["measured"]


def test_the_tune_row_is_ten_previews_after_slider_changes(quick_bench):
    tune = next(f for f in quick_bench["figures"] if f["figure"] == bench.TUNE)
    assert tune["size"] == "{}x{}".format(*bench.TUNE_SIZE)
    changes = tune["detail"]["changes"]
    assert len(changes) == len(bench.TUNE_CHANGES) == 10 and all(map(_positive, changes))
    assert tune["seconds"] == pytest.approx(statistics.median(changes))
    computed = tune["detail"]["computed"]
    assert computed[0] == ["render"], "a render slider recomputes only render"
    assert computed[3] == ["luminance", "render"]
    assert computed[7] == ["highlights", "color", "luminance", "render"]
    assert not any({"features", "disparity", "filtering"} & set(nodes) for nodes in computed)
    row = next(t for t in quick_bench["targets"] if t["target"].startswith("tune preview"))
    assert f"{1000 * tune['seconds']:.0f} ms" in row["measured"]
