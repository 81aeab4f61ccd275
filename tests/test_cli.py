"""The command line end to end: the demo, caching and invalidation, exit codes and errors."""

from __future__ import annotations

import json
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import OpenImageIO as oiio
import pytest
from conftest import PAPER_NODES, copy_demo_pair, run_starfx

import starfx
from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.imaging.imageio import read_image, write_image
from starfx.engine.run import execution, planning, runner, sources, walk
from starfx.engine.run.planning import PairFiles
from starfx.engine.shoot.pairs import discover_pairs
from starfx.engine.store.cache import Cache
from starfx.stages.filtering import full_size_disparity


def test_demo_writes_image_manifest_and_run_summary(demo_run):
    out = demo_run.out
    manifest = demo_run.manifest()
    assert manifest["status"] == "ok" and manifest["error"] is None
    assert set(manifest["nodes"]) == PAPER_NODES
    assert manifest["highlights"], "the demo has lamps"
    for record in manifest["highlights"]:
        assert set(record) >= {
            "x",
            "y",
            "radius_px",
            "hue_deg",
            "saturation",
            "color_class",
            "disparity",
            "luminance",
        }
    rendered = read_image(out / "demo.png").pixels
    base = read_image(Path(manifest["base"])).pixels
    assert rendered.shape == base.shape and rendered.dtype == base.dtype
    assert not np.array_equal(rendered, base), "stars were added"
    summary = json.loads((out / "run.json").read_text())
    assert summary["pairs"]["demo"]["status"] == "ok"
    assert summary["pipeline"].endswith("default.yaml")


def test_filtering_keeps_a_working_size_float_map_that_comes_to_the_base_frame(
    demo_run, demo_scene
):
    artifacts = demo_run.manifest()["nodes"]["filtering"]["artifacts"]
    path = Path(artifacts["disparity"])
    assert path.suffix == ".png" and path.is_absolute()
    stored = read_image(path)
    assert "half floats" in stored.attributes["ImageDescription"]
    working = demo_run.manifest()["nodes"]["disparity"]["artifacts"]["disparity"]
    assert stored.pixels.shape == read_image(Path(working)).pixels.shape
    assert stored.pixels.shape[1] < demo_scene.base.shape[1]
    loaded = starfx.load(demo_run.out / "demo.json", "filtering")
    full = full_size_disparity(loaded, demo_scene.base)
    assert full.dtype == np.float32 and full.shape == demo_scene.base.shape[:2]
    assert np.isfinite(full).mean() > 0.99


def test_rerun_is_fully_cached(tmp_path: Path):
    cold = run_starfx("--quiet", out=tmp_path / "out", cache=tmp_path / "cache")
    cold_cached = cold.cached()
    warm = run_starfx("--quiet", out=tmp_path / "out", cache=tmp_path / "cache")
    assert cold.returncode == warm.returncode == 0
    assert not any(cold_cached.values())
    assert all(warm.cached().values())


def test_render_param_recomputes_only_render(demo_run, tmp_path: Path):
    cache = demo_run.out.parent / "cache"
    run = run_starfx("--quiet", "--set", "render.strength=2.5", out=tmp_path / "out", cache=cache)
    assert run.returncode == 0, run.stderr
    assert [node for node, cached in run.cached().items() if not cached] == ["render"]
    assert run.manifest()["nodes"]["render"]["params"]["strength"] == 2.5


def _demo_pair(demo_run, tmp_path: Path):
    """The demo's pair, copied as ``one`` into ``tmp_path / "in"``, discovered."""
    return discover_pairs([copy_demo_pair(demo_run, tmp_path / "in", "one")]).pairs[0]


def test_a_render_rerun_takes_the_decoded_base_from_the_cache(
    demo_run, tmp_path: Path, monkeypatch
):
    """With ``keep_decoded``, rerunning the render does not decode the base image again, and
    writes the very bytes a run that decodes it writes; a damaged cached copy is decoded
    afresh; the megapixel limit still holds."""
    pair = _demo_pair(demo_run, tmp_path)
    decoded: list[str] = []
    read_file = sources.read_image

    def counting_read(path, *limit):
        if Path(path).parent == pair.base.parent:  # the pair's images, not the texture
            decoded.append(Path(path).name)
        return read_file(path, *limit)

    monkeypatch.setattr(sources, "read_image", counting_read)

    def run(cache: Path, strength: float, max_megapixels: float | None = None) -> dict:
        decoded.clear()
        pipeline = load_pipeline("default", [f"render.strength={strength}"])
        plan = planning.plan_pair(pair, pipeline, Cache(cache))
        out = tmp_path / f"out-{cache.name}-{strength}"
        out.mkdir()
        files = PairFiles(max_megapixels, keep_decoded=True)
        return execution.execute_pair(plan, cache, out, 1, files)

    first = run(tmp_path / "warm", 1.5)
    assert first["status"] == "ok" and sorted(decoded) == ["one_L.png", "one_R.png"]
    rerun = run(tmp_path / "warm", 2.0)
    assert rerun["status"] == "ok" and decoded == []
    fresh = run(tmp_path / "fresh", 2.0)
    assert fresh["status"] == "ok" and "one_L.png" in decoded
    assert Path(rerun["output"]["path"]).read_bytes() == Path(fresh["output"]["path"]).read_bytes()

    copy = next(Path(tmp_path / "warm").glob("entries/*/*/pixels.tif"))
    damaged = bytearray(copy.read_bytes())
    damaged[-7] ^= 0xFF
    copy.write_bytes(bytes(damaged))
    repaired = run(tmp_path / "warm", 2.5)
    assert repaired["status"] == "ok" and decoded == ["one_L.png"], "damaged copy: decoded"
    assert run(tmp_path / "warm", 3.0)["status"] == "ok" and decoded == [], "and stored again"

    refused = run(tmp_path / "warm", 3.5, max_megapixels=0.01)
    assert refused["status"] == "failed" and "--max-megapixels" in refused["error"]


def test_by_default_the_decoded_base_is_not_kept(demo_run, tmp_path: Path):
    pair = _demo_pair(demo_run, tmp_path)
    pipeline = load_pipeline("default", [])
    plan = planning.plan_pair(pair, pipeline, Cache(tmp_path / "cache"))
    (tmp_path / "out").mkdir()
    manifest = execution.execute_pair(plan, tmp_path / "cache", tmp_path / "out", 1, PairFiles())
    assert manifest["status"] == "ok"
    assert not list((tmp_path / "cache").glob("entries/*/*/pixels.tif"))


def test_jobs_is_the_core_budget(demo_run, tmp_path: Path, monkeypatch):
    """-j 1 keeps a pair on one core; the default -j gives a lone pair every core."""
    threads = []

    def execute_pair(plan, cache_root, out_dir, cores, decoding):
        threads.append(cores)
        return {"pair": plan.pair.name}

    monkeypatch.setattr(runner, "execute_pair", execute_pair)
    pair = _demo_pair(demo_run, tmp_path)
    pipeline = load_pipeline("default", [])
    cache = Cache(tmp_path / "cache")
    for jobs in (1, runner.ALL_CORES):
        plans = [planning.plan_pair(pair, pipeline, cache)]
        runner.run_pairs(plans, cache, tmp_path / "out", jobs, False, PairFiles())
    assert threads == [1, runner.ALL_CORES]


def test_a_result_to_render_again_runs_in_a_worker(demo_run, tmp_path: Path, monkeypatch):
    """A pair whose nodes are all cached but whose result file is another look's (a look
    toggled back: the cache keeps no final image) is rendered again in a worker, where pairs
    run side by side; an unchanged rerun finishes in the run's own process."""
    sent = []

    def computed(plans, cache, out_dir, n_jobs, files, scheduler, finish):
        sent.extend(plan.pair.name for plan in plans)
        for plan in plans:
            yield runner._finished(plan, cache.root, out_dir, 1, files, finish)

    monkeypatch.setattr(runner, "_computed", computed)
    pair = _demo_pair(demo_run, tmp_path)
    cache = Cache(demo_run.out.parent / "cache")

    def workers_given(strength: float) -> list[str]:
        sent.clear()
        pipeline = load_pipeline("default", [f"render.strength={strength}"])
        plans = [planning.plan_pair(pair, pipeline, cache)]
        runner.run_pairs(plans, cache, tmp_path / "out", 2, False, PairFiles())
        return list(sent)

    assert workers_given(1.7) == [pair.name]
    assert workers_given(1.7) == []
    assert workers_given(1.9) == [pair.name]
    assert workers_given(1.7) == [pair.name], "its render is cached, its result file is not"
    assert workers_given(1.7) == []


def test_the_core_budget_reaches_openimageio(demo_run, tmp_path: Path):
    """Each core of the budget is a worker of OpenImageIO's pool (which has one fewer than its
    ``threads``), and there are two at least: with fewer it leaves a zip TIFF's deflating to
    libtiff, which ignores the level asked for."""
    pair = _demo_pair(demo_run, tmp_path)
    pipeline = load_pipeline("default", [])
    cache = demo_run.out.parent / "cache"
    (tmp_path / "out").mkdir()
    for cores, expected in ((1, 3), (2, 3), (4, 5)):
        plan = planning.plan_pair(pair, pipeline, Cache(cache))
        execution.execute_pair(plan, cache, tmp_path / "out", cores, PairFiles())
        assert (cv2.getNumThreads(), oiio.get_int_attribute("threads")) == (cores, expected)
    cv2.setNumThreads(runner.ALL_CORES)
    oiio.attribute("threads", execution.openimageio_threads(runner.ALL_CORES))


def test_highlight_threshold_recomputes_highlights_and_its_descendants(demo_run, tmp_path: Path):
    cache = demo_run.out.parent / "cache"
    run = run_starfx(
        "--quiet", "--set", "highlights.max_elongation=1.4", out=tmp_path / "out", cache=cache
    )
    assert run.returncode == 0, run.stderr
    recomputed = {node for node, cached in run.cached().items() if not cached}
    assert recomputed == {"highlights", "color", "luminance", "render"}


def test_touching_an_input_recomputes_everything_downstream(demo_run, tmp_path: Path):
    pair = copy_demo_pair(demo_run, tmp_path / "pairs", "street")
    cache = demo_run.out.parent / "cache"
    first = run_starfx("--quiet", str(pair), out=tmp_path / "out", cache=cache)
    # Same content as the demo: same entries; the render, whose image the cache does not keep,
    # runs again for the result file this new output folder lacks.
    assert [n for n, cached in first.cached("street").items() if not cached] == ["render"]
    assert "rebuilt" in first.manifest("street")["nodes"]["render"]
    match = read_image(pair / "street_R.png").pixels.copy()
    match[3, 5] ^= 2  # one pixel of the match image only (not the one test_inspect edits)
    write_image(pair / "street_R.png", match)
    second = run_starfx("--quiet", str(pair), out=tmp_path / "out", cache=cache)
    recomputed = {node for node, cached in second.cached("street").items() if not cached}
    assert recomputed == {
        "features",
        "calibration",
        "disparity",
        "filtering",
        "luminance",
        "render",
    }


def test_a_failing_pair_does_not_stop_the_others(demo_run, tmp_path: Path):
    pairs = copy_demo_pair(demo_run, tmp_path / "pairs", "good")
    (pairs / "broken_L.png").write_bytes(b"")
    shutil.copy(pairs / "good_R.png", pairs / "broken_R.png")
    run = run_starfx(
        "--quiet", str(pairs), out=tmp_path / "out", cache=demo_run.out.parent / "cache"
    )
    assert run.returncode == 1
    assert run.manifest("good")["status"] == "ok" and (tmp_path / "out" / "good.png").is_file()
    broken = run.manifest("broken")
    assert broken["status"] == "failed" and "broken_L.png: file is empty" in broken["error"]
    assert not (tmp_path / "out" / "broken.png").exists()
    assert "broken failed" in run.stderr and "Traceback" not in run.stderr
    summary = json.loads((tmp_path / "out" / "run.json").read_text())
    assert {name: p["status"] for name, p in summary["pairs"].items()} == {
        "broken": "failed",
        "good": "ok",
    }


def test_pairs_of_different_sizes_say_both_sizes(demo_run, tmp_path: Path):
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    base = read_image(Path(demo_run.manifest()["base"])).pixels
    write_image(pairs / "odd_L.png", base)
    write_image(pairs / "odd_R.png", base[:700, :1000])
    run = run_starfx("--quiet", str(pairs), out=tmp_path / "out", cache=tmp_path / "cache")
    assert run.returncode == 1
    assert "1000x700" in run.manifest("odd")["error"] and "1200x800" in run.manifest("odd")["error"]


@pytest.mark.parametrize(
    "args, words",
    [
        (["-p", "no-such-pipeline"], "pipeline 'no-such-pipeline'"),
        (["--set", "render.strength=loud"], "render.strength must be a number"),
        (["--set", "render.texture=missing.png"], "texture 'missing.png'"),
        (["/no/such/folder"], "/no/such/folder: no such file or folder"),
        (["-j", "0"], "needs at least 1 job"),
    ],
)
def test_usage_errors_exit_2_with_one_line(tmp_path: Path, args, words):
    run = run_starfx(*args, out=tmp_path / "out", cache=tmp_path / "cache")
    assert run.returncode == 2
    assert words in run.stderr and run.stderr.count("\n") == 1 and "Traceback" not in run.stderr


def test_an_output_folder_holding_input_images_is_refused(demo_run, tmp_path: Path):
    shutil.copy(demo_run.manifest()["base"], tmp_path / "x.png")
    shutil.copy(demo_run.manifest()["base"], tmp_path / "x_L.png")
    shutil.copy(demo_run.manifest()["match"], tmp_path / "x_R.png")
    before = {path.name: path.read_bytes() for path in tmp_path.iterdir()}
    for lone in ("skip", "run"):  # x.png skipped, whose name pair x's result takes; or alone
        run = run_starfx(str(tmp_path), "--lone", lone, out=tmp_path, cache=tmp_path / "cache")
        assert run.returncode == 2, run.stderr
        assert ("holds input images" if lone == "skip" else "share the name 'x'") in run.stderr
    (tmp_path / "x.png").rename(tmp_path / "holiday.png")  # a lone shot that clashes with none
    before["holiday.png"] = before.pop("x.png")
    run = run_starfx(str(tmp_path), out=tmp_path, cache=tmp_path / "cache")
    assert run.returncode == 2 and "holds input images" in run.stderr
    assert {path.name: path.read_bytes() for path in tmp_path.glob("*.png")} == before


def test_an_output_folder_on_the_way_down_to_the_inputs_is_refused(demo_run, tmp_path: Path):
    """A card's photos lie in DCIM/100CANON/: results written into the card or DCIM/ would be
    taken for photos by the next run of the card, or (a run.json marks an output folder) hide
    the photos below. A new folder inside the card, or one above the folder named, is fine."""
    from starfx.commands.run import refuse_overwriting_inputs
    from starfx.engine.shoot.pairs import discover_pairs
    from starfx.errors import ConfigError

    folder = tmp_path / "card" / "DCIM" / "100CANON"
    folder.mkdir(parents=True)
    for side in ("L", "R"):
        shutil.copy(
            demo_run.manifest()["base" if side == "L" else "match"], folder / f"x_{side}.png"
        )
    card = tmp_path / "card"
    pairs = discover_pairs([card]).pairs
    for out, shown in ((card, "DCIM/100CANON/x_L.png"), (card / "DCIM", "100CANON/x_L.png")):
        refused = f"{out}: the output folder holds input images ({shown}); choose another -o"
        with pytest.raises(ConfigError, match=re.escape(refused)):
            refuse_overwriting_inputs(pairs, out, [card])
    for inputs, out in ((card, card / "starfx-out"), (folder, card)):
        refuse_overwriting_inputs(pairs, out, [inputs])


def test_python_m_and_console_script_agree():
    script = Path(sys.executable).parent / "starfx"
    outputs = [
        subprocess.run(command, capture_output=True, text=True)
        for command in ([sys.executable, "-m", "starfx", "list"], [str(script), "list"])
    ]
    assert [o.returncode for o in outputs] == [0, 0]
    assert outputs[0].stdout == outputs[1].stdout
    assert "stage calibration: align-rows, hartley" in outputs[0].stdout
    assert "aperture-6" in outputs[0].stdout and "default" in outputs[0].stdout


@pytest.mark.slow  # three pairs in loky workers
def test_16_bit_float_and_gray_pairs_in_parallel_keep_their_format(demo_scene, tmp_path: Path):
    """-j 2 over three pairs: each result has its base's format, bit depth and metadata."""
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    for side, image in (("L", demo_scene.base), ("R", demo_scene.match)):
        meta = {"Artist": "night shooter", "DateTime": "2026:12:14 21:00:00"}
        write_image(pairs / f"deep_{side}.tif", image.astype(np.uint16) * 257, meta)
        write_image(pairs / f"hdr_{side}.exr", image.astype(np.float32) / 255.0)
        write_image(pairs / f"gray_{side}.png", image.mean(axis=2).round().astype(np.uint8))
    run = run_starfx(str(pairs), "-j", "2", out=tmp_path / "out", cache=tmp_path / "cache")
    assert run.returncode == 0, run.stderr
    assert re.search(r"3/3 \[.*(pair/s|s/pair)\]", run.stderr), "the bar counts pairs"
    expected = {"deep.tif": np.uint16, "hdr.exr": np.float32, "gray.png": np.uint8}
    for name, dtype in expected.items():
        result = read_image(tmp_path / "out" / name)
        assert result.pixels.dtype == dtype and result.pixels.shape == (800, 1200, 3)
        assert len(run.manifest(name.split(".")[0])["highlights"]) == len(demo_scene.lamps)
    assert read_image(tmp_path / "out" / "deep.tif").attributes["Artist"] == "night shooter"
    serial = run_starfx(
        str(pairs), "-j", "1", "--quiet", out=tmp_path / "serial", cache=tmp_path / "c2"
    )
    assert serial.returncode == 0 and serial.stderr == ""
    for name in expected:
        parallel_bytes = (tmp_path / "out" / name).read_bytes()
        assert (tmp_path / "serial" / name).read_bytes() == parallel_bytes
    for name in ("deep.tif", "hdr.exr"):
        assert read_image(tmp_path / "out" / name).attributes["compression"] == "zip"
    assert _zlib_levels_of_strips(tmp_path / "serial" / "deep.tif") == {0}, "level 1 at -j 1 too"


def _zlib_levels_of_strips(path: Path) -> set[int]:
    """The FLEVEL field of each strip's zlib header in a little-endian deflate TIFF: 0 for
    zlib level 1, 2 for its default level 6."""
    data = path.read_bytes()
    assert data[:4] == b"II*\0", "a little-endian classic TIFF"
    ifd = struct.unpack_from("<I", data, 4)[0]
    entries = {}
    for index in range(struct.unpack_from("<H", data, ifd)[0]):
        tag, kind, count, value = struct.unpack_from("<HHII", data, ifd + 2 + 12 * index)
        entries[tag] = (kind, count, value)
    assert entries[259][2] == 8, "Adobe deflate"
    kind, count, value = entries[273]  # StripOffsets, SHORT or LONG
    code = "H" if kind == 3 else "I"
    offsets = struct.unpack_from(f"<{count}{code}", data, value) if count > 1 else (value,)
    return {data[offset + 1] >> 6 for offset in offsets}


def test_an_inline_texture_generator_is_a_cached_node(demo_run, tmp_path: Path):
    pipeline = tmp_path / "inline.yaml"
    pipeline.write_text(
        "extends: default\n"
        "nodes:\n"
        "  render:\n"
        "    params:\n"
        "      texture: {impl: aperture, params: {blades: 8, roundness: 0.2}}\n"
    )
    cache = demo_run.out.parent / "cache"

    def texture_entries() -> list[Path]:
        return [
            record.parent
            for record in cache.glob("entries/*/*/entry.json")
            if json.loads(record.read_text())["node"] == "render.texture"
        ]

    before = set(texture_entries())
    first = run_starfx("--quiet", "-p", str(pipeline), out=tmp_path / "a", cache=cache)
    assert first.returncode == 0, first.stderr
    made = set(texture_entries()) - before
    assert len(made) == 1
    (entry,) = made
    alpha = read_image(next(entry.glob("image.*"))).pixels
    assert alpha.dtype == np.float32 and alpha.max() == pytest.approx(1.0)
    second = run_starfx(
        "--quiet",
        "-p",
        str(pipeline),
        "--set",
        "render.strength=1.5",
        out=tmp_path / "b",
        cache=cache,
    )
    assert second.returncode == 0 and set(texture_entries()) - before == made
    default_render = demo_run.manifest()["nodes"]["render"]["key"]
    assert first.manifest()["nodes"]["render"]["key"] != default_render
    bad = tmp_path / "bad.yaml"
    bad.write_text(pipeline.read_text().replace("blades: 8", "blades: eight"))
    refused = run_starfx("-p", str(bad), out=tmp_path / "c", cache=cache)
    assert refused.returncode == 2 and "render.texture.blades must be an integer" in refused.stderr


def test_list_names_each_implementations_params_with_their_defaults(capsys):
    from starfx.cli import main

    assert main(["list", "disparity/sgbm"]) == 0
    described = capsys.readouterr().out
    assert described.startswith("disparity/sgbm: ")
    assert "  inputs: base, match, calibration\n" in described
    assert "    block_size: 5  # between 1 and 255\n" in described
    assert "    colour: auto  # one of auto, rgb, luma\n" in described
    assert "    stretch_percentiles: [0.5, 99.5]  # between 0 and 100\n" in described
    assert "    speckle_window: 100  # at least 0\n" in described
    assert main(["list", "render"]) == 0
    described = capsys.readouterr().out
    assert "render/eq12: " in described and "render/linear: " in described
    assert "    texture: aperture-6  # a file, or a shipped texture\n" in described
    for target, words in (("nosuch", "unknown stage 'nosuch'"), ("render/nope", "'nope'")):
        assert main(["list", target]) == 2
        error = capsys.readouterr().err
        assert words in error and error.count("\n") == 1


def test_the_result_image_is_kept_once_as_the_result_file(tmp_path: Path):
    import starfx

    out, cache = tmp_path / "out", tmp_path / "cache"
    assert run_starfx("--quiet", out=out, cache=cache).returncode == 0
    manifest = json.loads((out / "demo.json").read_text())
    assert set(manifest["nodes"]["render"]["artifacts"]) == {"preview"}, "no copy in the cache"
    written = (out / "demo.png").read_bytes()
    loaded = starfx.load(out / "demo.json", "render")["image"]
    assert np.array_equal(loaded, read_image(out / "demo.png").pixels)

    (out / "demo.png").unlink()
    dry = run_starfx("-n", "--json", out=out, cache=cache)
    (pair,) = json.loads(dry.stdout)["pairs"]
    planned = {name: node["verdict"] for name, node in pair["nodes"].items()}
    assert [name for name, verdict in planned.items() if verdict != "cached"] == ["render"]
    assert pair["nodes"]["render"]["reasons"] == [walk.RESULT_REBUILT]
    again = run_starfx("--quiet", out=out, cache=cache)
    assert [n for n, cached in again.cached().items() if not cached] == ["render"]
    assert (out / "demo.png").read_bytes() == written
    assert all(run_starfx("--quiet", out=out, cache=cache).cached().values()), "then cached"
