"""Hostile input, round two: each class ends in a one-line error with the right exit code."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import copy_demo_pair

from starfx.engine.imaging.imageio import read_image, write_image


def _starfx(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """``starfx ARGS`` run in ``cwd``, its cache there too unless ``--cache`` says otherwise
    (never the user's cache folder, the default)."""
    environment = {**os.environ, "STARFX_CACHE": str(Path(cwd) / ".starfx-cache")}
    return subprocess.run(
        [sys.executable, "-m", "starfx", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=environment,
    )


def _one_line_error(done: subprocess.CompletedProcess, *words: str) -> None:
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("starfx: error:"), done.stderr
    assert "Traceback" not in done.stderr
    for word in words:
        assert word in lines[0], lines[0]


@pytest.mark.parametrize(
    "args, words",
    [
        (["run", "-p", "/no/such.yaml"], ["/no/such.yaml"]),
        (["graph", "-p", "/no/such.yaml"], ["/no/such.yaml"]),
        (["run", "--set", "render.texture=/no/x.png"], ["/no/x.png"]),
        (["run", "-p", "u*"], ["u*"]),  # a pattern names no shipped pipeline
    ],
)
def test_a_missing_absolute_path_or_a_pattern_is_a_config_error(tmp_path: Path, args, words):
    out = ["-o", str(tmp_path / "out")] if args[0] == "run" else []
    _one_line_error(_starfx(*args, *out, cwd=tmp_path), *words)


@pytest.mark.parametrize(
    "args, words",
    [
        (["run", "--set", "render.strength=.nan"], ["render.strength"]),
        (["run", "--set", "render.strength=.inf"], ["render.strength"]),
        (["run", "--max-megapixels", "nan"], ["--max-megapixels"]),
        (["run", "--max-megapixels", "-5"], ["--max-megapixels"]),
        (["cache", "gc", "--max-size", "inf"], ["--max-size"]),
        (["cache", "gc", "--max-size=-5G"], ["--max-size"]),
    ],
)
def test_nan_infinite_and_negative_values_are_refused(tmp_path: Path, args, words):
    cache = tmp_path / "cache"
    (cache / "entries").mkdir(parents=True)
    kept = cache / "entries" / "ab"
    kept.mkdir()
    extra = ["--cache", str(cache)] if args[0] == "cache" else ["-o", str(tmp_path / "out")]
    _one_line_error(_starfx(*args, *extra, cwd=tmp_path), *words)
    assert kept.is_dir(), "nothing was removed"


def test_the_same_folder_twice_or_a_folder_and_its_own_files_find_each_pair_once(
    demo_run, tmp_path: Path
):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "a")
    for inputs in ([shoot, shoot], [shoot, shoot / "a_L.png", shoot / "a_R.png"]):
        done = _starfx("run", "-n", "--json", *map(str, inputs), "-o", "out", cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        assert [pair["pair"] for pair in json.loads(done.stdout)["pairs"]] == ["a"]


@pytest.mark.parametrize(
    "args, words",
    [
        (["texture", "make", "-o", "t.xyz"], ["t.xyz"]),
        (["texture", "make", "-o", "t.jpg"], ["t.jpg", "16-bit"]),
        (["texture", "make", "-o", "t.png", "--preview", "p.xyz"], ["p.xyz"]),
        (["run", "--backend", "dask", "--scheduler", "not-a-url"], ["not-a-url"]),
    ],
)
def test_unwritable_formats_and_bad_addresses_are_one_line_errors(tmp_path: Path, args, words):
    _one_line_error(_starfx(*args, cwd=tmp_path), *words)


@pytest.mark.parametrize(
    "record",
    [
        "null",
        *(
            pytest.param(r, marks=pytest.mark.slow)
            for r in ('{"artifacts": []}', "{}", "[]", '{"artifacts": {"a": 1}}')
        ),
    ],
)
def test_an_entry_record_of_the_wrong_shape_is_recomputed_and_repairable(
    demo_run, tmp_path: Path, record
):
    pairs = copy_demo_pair(demo_run, tmp_path / "pairs", "a")
    cache = tmp_path / "cache"
    first = _starfx("run", "--quiet", str(pairs), "-o", "out", "--cache", str(cache), cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    manifest = json.loads((tmp_path / "out" / "a.json").read_text())
    entry = Path(next(iter(manifest["nodes"]["features"]["artifacts"].values()))).parent
    (entry / "entry.json").write_text(record)

    again = _starfx("run", "--quiet", str(pairs), "-o", "out", "--cache", str(cache), cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    rerun = json.loads((tmp_path / "out" / "a.json").read_text())
    assert [n for n, r in rerun["nodes"].items() if not r["cached"]] == ["features"]
    (entry / "entry.json").write_text(record)  # the rerun stored it anew: break it again
    for command, code in (
        (["ls"], 0),
        (["verify"], 1),
        (["verify", "--discard"], 0),
        (["gc", "--max-size", "1G"], 0),
    ):
        done = _starfx("cache", *command, "--cache", str(cache), cwd=tmp_path)
        assert done.returncode == code and "Traceback" not in done.stderr, (command, done.stderr)
    assert not entry.exists(), "verify --discard removed it"


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda m: m["nodes"]["render"].update(key="../m/evil"), ["render", "not a cache key"]),
        (lambda m: m["nodes"]["render"].pop("impl"), ["render", "'impl'"]),
        (lambda m: m["nodes"]["render"].pop("key"), ["render", "'key'"]),
        (lambda m: m.pop("status"), ["not a pair's manifest"]),
        (
            lambda m: (
                m.pop("cache"),
                m["nodes"]["render"].update(artifacts={"image": "/etc/passwd"}),
            ),
            ["no cache folder"],
        ),
    ],
)
def test_inspect_and_load_do_not_trust_the_manifest(demo_run, tmp_path: Path, edit, words):
    manifest = json.loads((demo_run.out / "demo.json").read_text())
    edit(manifest)
    path = tmp_path / "demo.json"
    path.write_text(json.dumps(manifest))
    for args in (["inspect", str(path), "render"], ["inspect", str(path)]):
        done = _starfx(*args, cwd=tmp_path)
        if "no cache folder" in words and args[-1] != "render":
            assert done.returncode == 0, done.stderr  # the table needs no cache entry
            continue
        _one_line_error(done, *words)
    code = "import starfx, sys; starfx.load(sys.argv[1], 'render')"
    done = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True)
    assert done.returncode == 1 and "Traceback" in done.stderr  # an exception, as an API raises
    assert "ConfigError" in done.stderr or "StarfxError" in done.stderr, done.stderr


def test_inspect_of_a_compare_json_says_what_it_is(tmp_path: Path):
    path = tmp_path / "compare.json"
    # compare.json's own "nodes": which are shared by the variants and which differ
    path.write_text(json.dumps({"variants": ["a", "b"], "nodes": {"render": {"shared": False}}}))
    _one_line_error(_starfx("inspect", str(path), cwd=tmp_path), "compare.json")


@pytest.mark.parametrize("name", ["run", "compare", "x.sheet"])
def test_a_pair_named_like_a_file_of_the_run_is_refused(demo_run, tmp_path: Path, name):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", name)
    _one_line_error(_starfx("run", str(shoot), "-o", "out", cwd=tmp_path), name)


def test_an_image_too_small_to_match_fails_its_pair_with_its_name(demo_run, tmp_path: Path):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "good")
    for name, size in (("dot", (1, 1)), ("thin", (10, 2000))):
        for side in "LR":
            write_image(shoot / f"{name}_{side}.png", np.full((*size, 3), 40, np.uint8))
    done = _starfx("run", "--quiet", str(shoot), "-o", "out", cwd=tmp_path)
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    summary = json.loads((tmp_path / "out" / "run.json").read_text())["pairs"]
    assert summary["good"]["status"] == "ok"
    for name in ("dot", "thin"):
        assert summary[name]["status"] == "failed"
        assert f"{name}_L.png" in summary[name]["error"] and "at least" in summary[name]["error"]


@pytest.mark.slow  # four runs of the pipeline
def test_an_output_folder_inside_the_shoot_is_no_input(demo_run, tmp_path: Path):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "a")
    for out in ("shoot/out", "shoot/out", "other"):
        done = _starfx("run", "-n", "--json", "shoot", "-o", out, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        assert [p["pair"] for p in json.loads(done.stdout)["pairs"]] == ["a"]
        real = _starfx("run", "--quiet", "shoot", "-o", out, cwd=tmp_path)
        assert real.returncode == 0, real.stderr
    assert (shoot / "out" / "run.json").is_file()


def test_a_pipeline_file_named_dots_stays_inside_out(demo_run, tmp_path: Path):
    pairs = copy_demo_pair(demo_run, tmp_path / "pairs", "a")
    (tmp_path / "...yaml").write_text("extends: default\n")
    done = _starfx(
        "compare", "-n", "-p", "default", "-p", "...yaml", str(pairs), "-o", "ab", cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    assert all(
        line.startswith(("default/", "variant/", "dry run"))
        for line in done.stdout.splitlines()
        if not line.startswith("    ")
    )


def test_a_texture_over_the_megapixel_limit_is_refused_like_a_photo(demo_run, tmp_path: Path):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "a")
    write_image(tmp_path / "huge.png", np.zeros((3000, 3000), np.uint16))  # 9 MP, small file
    done = _starfx(
        "run", "--quiet", str(shoot), "-o", "out", "--max-megapixels", "5",
        "--set", "render.texture=huge.png", cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    error = json.loads((tmp_path / "out" / "run.json").read_text())["pairs"]["a"]["error"]
    assert "huge.png" in error and "--max-megapixels" in error


def test_linked_inputs_still_keep_outputs_out_of_their_folder(demo_run, tmp_path: Path):
    elsewhere = copy_demo_pair(demo_run, tmp_path / "elsewhere", "x")
    shoot = tmp_path / "shoot"
    shoot.mkdir()
    for side in "LR":
        (shoot / f"x_{side}.png").symlink_to(elsewhere / f"x_{side}.png")
    photo = shoot / "x.png"
    photo.write_bytes(b"a photo of the user's")
    # Not an input (else a lone shot, whose name clashes with the pair's): only the links are.
    done = _starfx("run", str(shoot), "-o", str(shoot), "--lone", "skip", cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert "output folder holds input images" in done.stderr.strip().splitlines()[-1]
    assert photo.read_bytes() == b"a photo of the user's"


def test_an_alias_bomb_inside_a_param_is_refused_at_once(tmp_path: Path):
    levels = ["&l0 [1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    levels += [f"&l{i} [{', '.join([f'*l{i - 1}'] * 9)}]" for i in range(1, 9)]
    (tmp_path / "bomb.yaml").write_text(  # its error message would print all 9^9 values
        "extends: default\nnodes:\n  luminance:\n    params:\n"
        f"      color_weights: {{red: [{', '.join(levels)}]}}\n"
    )
    started = time.monotonic()
    done = _starfx("run", "-p", "bomb.yaml", "-o", "out", cwd=tmp_path)
    assert time.monotonic() - started < 20
    _one_line_error(done, "bomb.yaml", "expands")
    assert len(done.stderr) < 500


def test_an_output_folder_that_is_a_file_is_a_config_error(tmp_path: Path):
    (tmp_path / "out").write_text("not a folder")
    for command in (["run"], ["compare", "-p", "default", "-p", "paper"]):
        _one_line_error(_starfx(*command, "-o", "out", cwd=tmp_path), "out", "not a folder")


@pytest.mark.parametrize("previous", ['{"nodes": []}', '{"nodes": {"render": 3}, "output": 1}'])
def test_a_previous_manifest_of_the_wrong_shape_is_replaced(demo_run, tmp_path: Path, previous):
    pairs = copy_demo_pair(demo_run, tmp_path / "pairs", "a")
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "a.json").write_text(previous)
    done = _starfx("run", "--quiet", str(pairs), "-o", "out", cwd=tmp_path)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
    assert json.loads((tmp_path / "out" / "a.json").read_text())["status"] == "ok"


def test_a_pair_with_a_long_name_is_written(demo_run, tmp_path: Path):
    name = "n" * 236  # its result and manifest names fit in 255 bytes, a temporary's did not
    pairs = copy_demo_pair(demo_run, tmp_path / "pairs", name)
    done = _starfx("run", "--quiet", str(pairs), "-o", "out", cwd=tmp_path)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
    assert (tmp_path / "out" / f"{name}.png").is_file()


def test_an_input_changed_during_a_run_never_poisons_the_cache(demo_run, tmp_path: Path):
    from starfx.engine.graph.pipeline import load_pipeline
    from starfx.engine.run.execution import execute_pair
    from starfx.engine.run.planning import PairFiles, plan_pair
    from starfx.engine.shoot.pairs import discover_pairs
    from starfx.engine.store.cache import Cache

    pairs = copy_demo_pair(demo_run, tmp_path / "pairs", "a")
    pair = discover_pairs([pairs]).pairs[0]
    pipeline, cache = load_pipeline("default"), Cache(tmp_path / "cache")
    original = pair.base.read_bytes()
    plan = plan_pair(pair, pipeline, cache)  # the keys: of the original photo
    other = np.flipud(read_image(pair.base).pixels).copy()
    write_image(pair.base, other)  # another photo arrives before the run decodes it
    manifest = execute_pair(plan, cache.root, tmp_path / "out", 1, PairFiles())
    assert manifest["status"] == "failed" and "changed while the run read it" in manifest["error"]
    pair.base.write_bytes(original)
    again = execute_pair(
        plan_pair(pair, pipeline, cache), cache.root, tmp_path / "out", 1, PairFiles()
    )
    assert again["status"] == "ok"
    result = read_image(tmp_path / "out" / "a.png").pixels
    assert np.array_equal(result, read_image(demo_run.out / "demo.png").pixels)


def _without_root_bypass(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """``starfx ARGS`` with file permissions that hold: as root, without the capabilities that
    bypass them (``setpriv``); as any other user, as is."""
    command = [sys.executable, "-m", "starfx", *args]
    if os.geteuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("running as root and setpriv is missing: permissions cannot hold")
        command = ["setpriv", "--bounding-set", "-dac_override,-dac_read_search", *command]
    environment = {**os.environ, "STARFX_CACHE": str(Path(cwd) / ".starfx-cache")}  # as _starfx
    return subprocess.run(command, capture_output=True, text=True, cwd=cwd, env=environment)


@pytest.mark.parametrize("unreadable", [pytest.param("b_R.png", marks=pytest.mark.slow), "c"])
def test_an_unreadable_file_or_folder_fails_alone(demo_run, tmp_path: Path, unreadable):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "a")
    copy_demo_pair(demo_run, shoot, "b")
    copy_demo_pair(demo_run, shoot / "c", "c")
    (shoot / unreadable).chmod(0)
    try:
        done = _without_root_bypass("run", "--quiet", "shoot", "-o", "out", cwd=tmp_path)
    finally:
        (shoot / unreadable).chmod(0o755)
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    errors = [line for line in done.stderr.splitlines() if f"shoot/{unreadable}" in line]
    assert len(errors) == 1 and "ermission denied" in errors[0], done.stderr
    summary = json.loads((tmp_path / "out" / "run.json").read_text())["pairs"]
    readable = {"a", "b", "c"} - {unreadable.split("_")[0]}
    assert {name for name, pair in summary.items() if pair["status"] == "ok"} == readable
    assert (tmp_path / "out" / "a.png").is_file()


def _in_mount_namespace(script: str, cwd: Path) -> subprocess.CompletedProcess:
    """``sh -c SCRIPT`` in a mount namespace of its own (its mounts vanish with it); a skip
    where this machine allows none (not root, no ``unshare``)."""
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("mounting a full or read-only folder needs root and unshare")
    probe = subprocess.run(["unshare", "-m", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"unshare -m is not allowed here: {probe.stderr.decode().strip()}")
    return subprocess.run(
        ["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, cwd=cwd
    )


def test_a_full_output_disk_fails_the_pairs_it_stops_and_says_so(demo_run, tmp_path: Path):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "a")
    copy_demo_pair(demo_run, shoot, "b")
    (tmp_path / "out").mkdir()
    # 3 MB: the first result (1.6 MB) and the manifests fit, the second result does not.
    starfx = f"{sys.executable} -m starfx run --quiet -j 1 shoot -o out --cache cache"
    done = _in_mount_namespace(
        f"mount -t tmpfs -o size=3m tmpfs out && {starfx}; echo rc=$?; cat out/run.json; ls -a out",
        tmp_path,
    )
    assert "rc=1" in done.stdout and "Traceback" not in done.stderr, done.stderr
    summary = json.loads(done.stdout.split("rc=1", 1)[1].rsplit("}", 1)[0] + "}")["pairs"]
    assert summary["a"]["status"] == "ok"
    assert summary["b"]["status"] == "failed"
    assert summary["b"]["error"].endswith("b.png: cannot write (No space left on device)")
    listed = done.stdout.rsplit("}", 1)[1].split()
    assert not [name for name in listed if ".w-" in name], "no temporary left behind"
    assert "b.png" not in listed, "nothing half written"
    for line in done.stderr.splitlines():
        assert "No space left on device" in line and "out/" in line, line


def test_a_read_only_output_folder_is_a_config_error(tmp_path: Path):
    (tmp_path / "out").mkdir()
    for target in ("out", "out/new"):
        done = _in_mount_namespace(
            f"mount --bind -o ro out out && {sys.executable} -m starfx run -o {target}",
            tmp_path,
        )
        _one_line_error(done, target, "Read-only file system")


@pytest.mark.parametrize(
    "settings, words",
    [
        (["render.size_fraction=-0.5"], ["render.size_fraction", "between 0 and 1", "-0.5"]),
        (["disparity.num_disparities=1"], ["num_disparities"]),  # no such param: named
        (["disparity.block_size=99999999999999999999"], ["disparity.block_size", "too large"]),
        (["features.n_features=-3"], ["features.n_features", "at least 1"]),
        (["luminance.hue_classes=[[red, 0, 400]]"], ["luminance.hue_classes", "360"]),
        (["render.texture={impl: aperture, params: {blades: 2}}"], ["blades", "3 and 64"]),
        (["render.texture={impl: star-filter, params: {points: 5}}"], ["points", "4, 6, 8"]),
        (["render.texture={impl: aperture, params: {size: 16}}"], ["size", "32 and 8192"]),
        (["render.impl=linear", "render.sizing=bogus"], ["sizing", "luminance, scale"]),
    ],
)
def test_a_param_out_of_its_range_is_refused_before_any_work(tmp_path: Path, settings, words):
    """The generators' own limits too: the specs declare them, the pipeline's read checks."""
    given = [word for setting in settings for word in ("--set", setting)]
    for dry_run in ([], ["-n"]):
        done = _starfx("run", *dry_run, *given, "-o", "out", cwd=tmp_path)
        _one_line_error(done, *words)
        assert not (tmp_path / "out").exists(), "nothing was made"


def test_a_pipeline_with_no_result_is_refused_before_any_work(tmp_path: Path):
    (tmp_path / "depth.yaml").write_text(
        "nodes:\n"
        "  features: {impl: orb, inputs: [base, match]}\n"
        "  calibration: {impl: hartley, inputs: [base, match, features]}\n"
    )
    for command in (["run"], ["compare", "-p", "default"]):
        done = _starfx(*command, "-p", "depth.yaml", "-o", "out", cwd=tmp_path)
        _one_line_error(done, "depth.yaml", "no node produces an 'image'")
        assert not (tmp_path / "out").exists(), "no work was done"


def test_a_half_float_exr_with_nan_and_an_rgba_png_run_and_say_what_changed(
    demo_run, tmp_path: Path
):
    from starfx.engine.imaging.imageio import read_metadata

    shoot = tmp_path / "shoot"
    shoot.mkdir()
    sides = {side: read_image(demo_run.manifest()[side]).pixels for side in ("base", "match")}
    for side, suffix in (("base", "L"), ("match", "R")):
        linear = (sides[side].astype(np.float32) / 255.0) ** 2.2
        if side == "base":
            linear[10:13, 20:22] = np.nan
            linear[40, 40] = np.inf
        write_image(shoot / f"hdr_{suffix}.exr", linear, pixel_type="half")
        alpha = np.full((*sides[side].shape[:2], 1), 255, np.uint8)
        write_image(shoot / f"rgba_{suffix}.png", np.concatenate([sides[side], alpha], axis=2))
    for attempt in ("cold", "cached"):
        done = _starfx("run", "--quiet", "shoot", "-o", "out", "--cache", "cache", cwd=tmp_path)
        assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
        hdr = json.loads((tmp_path / "out" / "hdr.json").read_text())
        rgba = json.loads((tmp_path / "out" / "rgba.json").read_text())
        if attempt == "cached":
            assert all(record["cached"] for record in hdr["nodes"].values())
        assert [w for w in hdr["warnings"] if "NaN" in w] == [
            "hdr_L.exr: 7 pixels were NaN or infinite; NaN made black, infinity the image's"
            " brightest finite value"
        ], attempt
        assert "rgba_L.png: its alpha channel is dropped; the result has none" in rgba["warnings"]
        assert "rgba_R.png: its alpha channel is dropped; the result has none" in rgba["warnings"]
    assert read_metadata(tmp_path / "out" / "hdr.exr")[2] == "half", "the input's own format"
    result = read_image(tmp_path / "out" / "hdr.exr").pixels
    assert np.isfinite(result).all() and result.max() > 0.5


def test_a_manifest_name_taken_by_a_folder_fails_that_pair_alone(demo_run, tmp_path: Path):
    pairs = copy_demo_pair(demo_run, tmp_path / "pairs", "a")
    copy_demo_pair(demo_run, pairs, "b")
    (tmp_path / "out" / "a.json").mkdir(parents=True)
    done = _starfx("run", "--quiet", "-j", "1", str(pairs), "-o", "out", cwd=tmp_path)
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    summary = json.loads((tmp_path / "out" / "run.json").read_text())["pairs"]
    assert summary["a"]["status"] == "failed" and summary["b"]["status"] == "ok"
    assert summary["a"]["error"].endswith("a.json: cannot write (Is a directory)")
