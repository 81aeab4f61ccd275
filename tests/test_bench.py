"""``starfx eval bench --quick``: every figure measured for real, in its table and its JSON.

Timings depend on the machine, so nothing here asserts how fast anything is: only that each
figure was measured, is a positive number, and that its ratios are the ratios of its numbers.
The shoot's pairs and its targets are also checked on their own, without a bench (fast).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import statistics
from pathlib import Path

import numpy as np
import pytest

from starfx.cli import main
from starfx.engine.imaging.imageio import read_image
from starfx.evaluation import bench, bench_table
from starfx.synthetic import night_scene

slow = pytest.mark.slow  # the bench itself: deselected by default; CI runs them


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory) -> tuple[dict, str, Path, str]:
    """The JSON, the printed table, the kept work folder and the progress of one quick bench."""
    folder = tmp_path_factory.mktemp("bench")
    path = folder / "bench.json"
    arguments = ["eval", "bench", "--quick", "--work", str(folder / "work"), "--json", str(path)]
    printed, said = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(printed), contextlib.redirect_stderr(said):
        assert main(arguments) == 0
    return json.loads(path.read_text()), printed.getvalue(), folder / "work", said.getvalue()


@pytest.fixture(scope="module")
def quick_bench(quick_run) -> dict:
    return quick_run[0]


def _positive(value) -> bool:
    return isinstance(value, float) and math.isfinite(value) and value > 0


@slow
def test_every_figure_is_measured(quick_bench):
    names = {(figure["figure"], figure["size"]) for figure in quick_bench["figures"]}
    for width, height in bench.QUICK_SIZES:
        size = f"{width}x{height}"
        for name in (bench_table.REFERENCE, bench_table.COLD, bench_table.CACHED, bench_table.WARM):
            assert (name, size) in names
    for jobs in (1, 2):
        batch = bench_table.batch_name(bench.QUICK_BATCH_PAIRS, jobs)
        assert (batch, "{}x{}".format(*bench.QUICK_SIZES[0])) in names
    for figure in quick_bench["figures"]:
        assert _positive(figure["seconds"]) and _positive(figure["peak_rss_mb"]), figure
        assert all(_positive(run) for run in figure["runs"])


@slow
def test_ratios_are_the_ratios_of_the_figures(quick_bench):
    figures = {(f["figure"], f["size"]): f for f in quick_bench["figures"]}
    for width, height in bench.QUICK_SIZES:
        size = f"{width}x{height}"
        reference, cold, warm = (
            figures[(name, size)]
            for name in (bench_table.REFERENCE, bench_table.COLD, bench_table.WARM)
        )
        assert cold["x_reference"] == pytest.approx(cold["seconds"] / reference["seconds"])
        assert warm["x_cold"] == pytest.approx(warm["seconds"] / cold["seconds"])
        assert set(cold["detail"]["nodes"]) >= {"features", "disparity", "filtering", "render"}
        assert all(_positive(seconds) for seconds in cold["detail"]["nodes"].values())


@slow
def test_reruns_compute_only_what_changed(quick_bench):
    figures = {(f["figure"], f["size"]): f for f in quick_bench["figures"]}
    size = "{}x{}".format(*bench.QUICK_SIZES[0])
    assert figures[(bench_table.CACHED, size)]["detail"]["computed"] == []
    assert figures[(bench_table.WARM, size)]["detail"]["computed"] == ["render"]
    assert len(figures[(bench_table.COLD, size)]["detail"]["computed"]) == 8


@slow
def test_the_table_is_printed(quick_run):
    document, printed, _, said = quick_run
    for figure in document["figures"]:
        assert f"{figure['figure']:40} {figure['size']:>9}" in printed
    assert "cold run, per node" in printed
    # Progress on stderr: a line as each figure is measured, with its seconds.
    lines = said.splitlines()
    assert lines[0] == "starfx bench: making the pairs (not timed)"
    assert len(lines) == 1 + len(document["figures"])  # one run of each
    for figure in document["figures"]:
        line = f"starfx bench: run 1 of 1: {figure['figure']}, {figure['size']}: "
        assert any(entry.startswith(line) for entry in lines), line


@slow
def test_the_cli_figures_are_whole_processes_against_the_reference_process(quick_bench):
    figures = {(f["figure"], f["size"]): f for f in quick_bench["figures"]}
    size = "{}x{}".format(*bench.QUICK_SIZES[0])
    reference = figures[(bench_table.CLI_REFERENCE, size)]
    cold = figures[(bench_table.CLI_COLD, size)]
    for name in (bench_table.CLI_COLD, bench_table.CLI_CACHED, bench_table.CLI_WARM):
        figure = figures[(name, size)]
        assert figure["x_reference"] == pytest.approx(figure["seconds"] / reference["seconds"])
    assert figures[(bench_table.CLI_WARM, size)]["x_cold"] == pytest.approx(
        figures[(bench_table.CLI_WARM, size)]["seconds"] / cold["seconds"]
    )
    assert _positive(figures[(bench_table.VERSION, size)]["seconds"])
    for writer in ("oiio", "starfx"):
        for cores in (1, 2):
            assert figures[(bench_table.png_name(writer, cores), size)]["detail"]["bytes"] > 0


@slow
def test_the_cache_footprint_and_its_target_are_reported(quick_bench):
    figures = {(f["figure"], f["size"]): f for f in quick_bench["figures"]}
    size = "{}x{}".format(*bench.QUICK_SIZES[0])
    detail = figures[(bench_table.COLD, size)]["detail"]
    assert detail["cache_bytes"] > detail["input_bytes"] > 0
    footprint = next(t for t in quick_bench["targets"] if t["target"].startswith("cache of"))
    assert f"{detail['cache_bytes'] / detail['input_bytes']:.2f} x" in footprint["measured"]


@slow
def test_the_tune_row_is_ten_previews_after_slider_changes(quick_bench):
    tune = next(f for f in quick_bench["figures"] if f["figure"] == bench_table.TUNE)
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


@slow
def test_the_shoot_rows_are_starfx_run_processes_of_its_jpegs(quick_run):
    document, printed, work, _ = quick_run
    figures = {(f["figure"], f["size"]): f for f in document["figures"]}
    size = "{}x{}".format(*bench.QUICK_SHOOT_SIZE)
    reference = figures[(bench_table.SHOOT_REFERENCE, size)]
    cold, cached, warm = (
        figures[(name, size)]
        for name in (bench_table.SHOOT_COLD, bench_table.SHOOT_CACHED, bench_table.SHOOT_WARM)
    )
    assert reference["pairs"] == 1
    for figure in (cold, cached, warm):
        assert figure["pairs"] == bench.QUICK_SHOOT_PAIRS == document["shoot"]["pairs"]
        assert figure["x_reference"] == pytest.approx(figure["per_pair"] / reference["seconds"])
        assert figure["detail"]["jobs"] == bench.ALL_CORES
    for figure in (cached, warm):
        assert figure["x_cold"] == pytest.approx(figure["seconds"] / cold["seconds"])
    assert len(cold["detail"]["computed"]) == 8
    assert cached["detail"]["computed"] == []
    assert warm["detail"]["computed"] == ["render"]
    shoot = sorted((work / "pairs" / f"shoot-{size}").iterdir())
    assert [path.suffix for path in shoot] == [".jpg"] * 2 * bench.QUICK_SHOOT_PAIRS
    assert cold["detail"]["input_bytes"] == sum(path.stat().st_size for path in shoot)
    assert cold["detail"]["cache_bytes"] > 0
    assert f"shoot {size}" in printed.split("cold run, per node")[1].splitlines()[0]
    rows = {t["target"]: t for t in document["targets"]}
    footprint = cold["detail"]["cache_bytes"] / cold["detail"]["input_bytes"]
    assert f"{footprint:.2f} x" in rows["shoot's cache <= 1 x its JPEG bytes"]["measured"]
    whole = cached["seconds"] / reference["seconds"]
    assert f"{whole:.4f} x" in rows["fully cached shoot <= 0.005 x a ref pair"]["measured"]
    assert f"shoot peak RSS <= 1.5 GB at -j {bench.ALL_CORES}" in rows


def test_the_shoot_is_camera_jpegs_with_seeded_sensor_noise(tmp_path):
    """Each pair of the shoot is the demo generator's, with Gaussian noise of a few levels,
    as quality 95 JPEGs; the same seed writes the same files."""
    width, height = bench.QUICK_SHOOT_SIZE
    for folder in (tmp_path / "a", tmp_path / "b"):
        folder.mkdir()
        assert bench._write_pair(folder, width, height, 1, shoot=True) > 0
    names = sorted(path.name for path in (tmp_path / "a").iterdir())
    assert names == ["street1_L.jpg", "street1_R.jpg"]
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    scene = night_scene(width, height, seed=1)
    for name, clean in zip(names, (scene.base, scene.match), strict=True):
        pixels = read_image(tmp_path / "a" / name).pixels[:, :, :3]
        assert pixels.shape == clean.shape
        error = pixels.astype(np.float64) - clean
        # the noise's levels and what JPEG at quality 95 adds
        assert bench.SENSOR_NOISE_LEVELS <= error.std() <= 2 * bench.SENSOR_NOISE_LEVELS


def _figure(name: str, pairs: int, seconds: float, peak_mb: float = 500.0, **detail):
    return bench_table.Figure(name, "6000x4000", pairs, seconds, [seconds], peak_mb, detail=detail)


def test_the_shoot_targets_are_of_its_rows():
    """Cold and warm per pair against one reference pair, the fully cached shoot whole, the
    largest process of the three runs, the cache against the shoot's JPEG bytes."""
    figures = [
        _figure(bench_table.SHOOT_REFERENCE, 1, 60.0),
        _figure(bench_table.SHOOT_COLD, 6, 5.34, 900.0, cache_bytes=90, input_bytes=100, jobs=2),
        _figure(bench_table.SHOOT_CACHED, 6, 0.3, 200.0),
        _figure(bench_table.SHOOT_WARM, 6, 2.4, 1600.0),
    ]
    bench_table.relate(figures)
    reference, cold, cached, warm = figures
    assert reference.x_reference == 1.0 and reference.x_cold is None
    assert cold.x_reference == pytest.approx(0.89 / 60) and cold.x_cold is None
    assert warm.x_reference == pytest.approx(0.4 / 60) and warm.x_cold == pytest.approx(2.4 / 5.34)
    assert cached.x_cold == pytest.approx(0.3 / 5.34)
    rows = {row["target"]: row for row in bench_table.shoot_targets(figures)}
    assert rows["shoot cold <= 0.015 x reference per pair"]["met"]
    assert not rows["shoot warm <= 0.006 x reference per pair"]["met"]
    assert rows["fully cached shoot <= 0.005 x a ref pair"]["met"]  # 0.3 s of 60
    assert rows["fully cached shoot <= 0.005 x a ref pair"]["measured"].startswith("0.0050 x")
    assert rows["shoot's cache <= 1 x its JPEG bytes"]["met"]
    peak = rows["shoot peak RSS <= 1.5 GB at -j 2"]
    assert peak["measured"] == "1.56 GB" and not peak["met"]  # the warm run's 1600 MB
