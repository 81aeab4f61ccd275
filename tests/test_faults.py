"""Fault injection, for real: bad files beside good ones, SIGKILL of a running starfx, damaged
cache files, two starfx processes on one cache, and byte-identical results throughout."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import flat_lamp_image, run_starfx, starfx_run_command

from starfx.engine.imaging.imageio import read_image, upright, write_image
from starfx.synthetic import night_scene

SMALL = {"width": 640, "height": 428}


def _write_pair(folder: Path, name: str, seed: int, suffix: str = ".png") -> None:
    scene = night_scene(**SMALL, seed=seed)
    write_image(folder / f"{name}_L{suffix}", scene.base)
    write_image(folder / f"{name}_R{suffix}", scene.match)


def _outputs(out: Path) -> dict[str, bytes]:
    """Every result image and manifest of a run, manifests without their timings, and the
    pixels of each contact sheet: a sheet is deflated in pieces of 2 MB, and ISA-L has been
    seen to choose other (as short) matches for one of them in another process, the file
    different, its pixels the same."""
    found = {}
    for path in _final_names(out, "*.png"):
        sheet = path.name.endswith(".sheet.png")
        found[path.name] = read_image(path).pixels.tobytes() if sheet else path.read_bytes()
    for path in _final_names(out, "*.json"):
        if path.name != "run.json":
            manifest = json.loads(path.read_text())
            found[path.name] = json.dumps(
                [manifest["status"], manifest["highlights"], manifest["output"]["sha256"]]
            ).encode()
    return found


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    """20 demo-style pairs, 5 of them bad, run once with -j 2."""
    folder = tmp_path_factory.mktemp("batch")
    pairs = folder / "shoot"
    pairs.mkdir()
    for seed in range(15):
        _write_pair(pairs, f"good{seed:02d}", seed)
    _write_pair(pairs, "empty", 20)
    (pairs / "empty_L.png").write_bytes(b"")
    _write_pair(pairs, "truncated", 21, ".jpg")
    jpeg = (pairs / "truncated_L.jpg").read_bytes()
    (pairs / "truncated_L.jpg").write_bytes(jpeg[: len(jpeg) // 2])
    _write_pair(pairs, "notimage", 22)
    (pairs / "notimage_R.png").write_text("these are my notes, not a photo\n")
    _write_pair(pairs, "sizes", 23)
    small = night_scene(width=600, height=400, seed=23).match
    write_image(pairs / "sizes_R.png", small)
    _write_pair(pairs, "huge", 24)
    write_image(pairs / "huge_L.png", np.zeros((3000, 3000, 3), np.uint8))
    (pairs / "lonely_L.png").write_bytes((pairs / "good00_L.png").read_bytes())
    run = run_starfx(
        str(pairs), "-j", "2", "--max-megapixels", "5", out=folder / "out", cache=folder / "cache"
    )
    return folder, run


BAD = {
    "empty": ["empty_L.png", "file is empty"],
    "truncated": ["truncated_L.jpg", "damaged", "Premature end of JPEG"],
    "notimage": ["notimage_R.png", "not a readable image"],
    "sizes": ["sizes_R.png", "600x400", "640x428", "equal sizes"],
    "huge": ["huge_L.png", "3000x3000", "megapixels", "--max-megapixels"],
}


def test_a_batch_with_bad_pairs_renders_every_good_one(batch):
    folder, run = batch
    out = folder / "out"
    assert run.returncode == 1
    results = [path.stem for path in out.glob("*.png") if not path.name.endswith(".sheet.png")]
    assert sorted(results) == [f"good{seed:02d}" for seed in range(15)] + ["lonely_L"]
    summary = json.loads((out / "run.json").read_text())
    assert len(summary["pairs"]) == 21
    statuses = {name: pair["status"] for name, pair in summary["pairs"].items()}
    assert {name for name, status in statuses.items() if status == "failed"} == set(BAD)
    assert summary["pairs"]["lonely_L"]["lone"] is True  # its match missing, it runs alone
    assert (
        "lonely_L: warning: a lone shot (no match image: pair 'lonely' has no match" in run.stderr
    )


@pytest.mark.parametrize("name", sorted(BAD))
def test_each_bad_pair_has_a_one_line_error_naming_its_file(batch, name):
    folder, run = batch
    manifest = json.loads((folder / "out" / f"{name}.json").read_text())
    assert manifest["status"] == "failed" and "\n" not in manifest["error"]
    for words in BAD[name]:
        assert words in manifest["error"], manifest["error"]
    assert "traceback" not in manifest, "a user's mistake is not a bug"
    assert f"{name} failed: " in run.stderr


@pytest.mark.slow  # the batch again at -j 1 and -j 2 (loky workers)
def test_results_are_byte_identical_across_runs_and_job_counts(batch, tmp_path: Path):
    folder, _ = batch
    pairs = tmp_path / "five"
    pairs.mkdir()
    for seed in range(3):
        for side in "LR":
            name = f"good{seed:02d}_{side}.png"
            (pairs / name).write_bytes((folder / "shoot" / name).read_bytes())
    serial = run_starfx(str(pairs), "-j", "1", "--quiet", out=tmp_path / "a", cache=tmp_path / "c1")
    parallel = run_starfx(
        str(pairs), "-j", "2", "--quiet", out=tmp_path / "b", cache=tmp_path / "c2"
    )
    assert serial.returncode == parallel.returncode == 0
    first = _outputs(tmp_path / "a")
    assert first == _outputs(tmp_path / "b")
    for name in ("good00.png", "good01.png", "good02.png"):
        assert first[name] == (folder / "out" / name).read_bytes(), "same as the batch run"


def _final_names(out: Path, pattern: str) -> list[Path]:
    """Files under final names: a writer's temporary file is hidden (a leading dot)."""
    return sorted(path for path in out.glob(pattern) if not path.name.startswith("."))


def _final_files_are_whole(out: Path) -> None:
    for path in _final_names(out, "*.json"):
        json.loads(path.read_text())
    for path in _final_names(out, "*.png"):
        read_image(path)


@pytest.mark.slow
def test_sigkill_at_any_moment_then_rerun_gives_the_same_outputs(tmp_path: Path):
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    for seed in range(3):
        _write_pair(pairs, f"p{seed}", 30 + seed)
    started = time.perf_counter()
    reference = run_starfx(
        str(pairs), "-j", "1", "--quiet", out=tmp_path / "ref", cache=tmp_path / "rc"
    )
    full_seconds = time.perf_counter() - started
    assert reference.returncode == 0
    command = starfx_run_command(
        str(pairs), "-j", "1", "--quiet", out=tmp_path / "out", cache=tmp_path / "cache"
    )
    # Kills spread over the run: while computing, while writing cache entries, while writing
    # the results. Each rerun starts from what the killed ones left.
    kills = 0
    for fraction in (0.15, 0.3, 0.45, 0.6, 0.75, 0.9, 0.97):
        process = subprocess.Popen(
            command, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        time.sleep(fraction * full_seconds)
        if process.poll() is None:
            os.kill(process.pid, signal.SIGKILL)
            kills += 1
        process.wait()
        _final_files_are_whole(tmp_path / "out")
    assert kills >= 3
    final = run_starfx(
        str(pairs), "-j", "1", "--quiet", out=tmp_path / "out", cache=tmp_path / "cache"
    )
    assert final.returncode == 0
    assert _outputs(tmp_path / "out") == _outputs(tmp_path / "ref")
    again = run_starfx(
        str(pairs), "-j", "1", "--quiet", out=tmp_path / "out", cache=tmp_path / "cache"
    )
    for name in ("p0", "p1", "p2"):
        assert all(again.cached(name).values()), "everything that finished was kept"
    leftovers = [*(tmp_path / "out").glob(".*"), *(tmp_path / "cache" / "staging").iterdir()]
    assert leftovers == [], "what killed writers left behind is cleared"


def test_a_damaged_cache_file_is_reported_and_recomputed_never_used(tmp_path: Path):
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    _write_pair(pairs, "street", 40)
    first = run_starfx(str(pairs), "--quiet", out=tmp_path / "out", cache=tmp_path / "cache")
    disparity = Path(first.manifest("street")["nodes"]["filtering"]["artifacts"]["disparity"])
    damaged = bytearray(disparity.read_bytes())
    damaged[len(damaged) // 2] ^= 0xFF  # same size: only the checksum can tell
    disparity.write_bytes(bytes(damaged))
    (Path(first.manifest("street")["nodes"]["features"]["artifacts"]["base_keypoints"])).unlink()
    verify = subprocess.run(
        [sys.executable, "-m", "starfx", "cache", "verify", "--cache", str(tmp_path / "cache")],
        capture_output=True,
        text=True,
    )
    assert verify.returncode == 1
    assert "disparity.png does not match its checksum" in verify.stdout
    assert "base_keypoints.npy is missing" in verify.stdout

    def run_with_new_luminance():
        return run_starfx(
            str(pairs),
            "--quiet",
            "--set",
            "luminance.c_intensity=2.0",
            out=tmp_path / "out",
            cache=tmp_path / "cache",
        )

    second = run_with_new_luminance()
    manifest = second.manifest("street")
    assert manifest["status"] == "ok"
    assert any("disparity.png is damaged" in warning for warning in manifest["warnings"])
    assert not second.cached("street")["filtering"], "recomputed, not used"
    third = run_with_new_luminance()
    assert all(third.cached("street").values()) and third.manifest("street")["warnings"] == []


def test_two_processes_on_one_cache_compute_each_entry_once(tmp_path: Path):
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    for seed in range(2):
        _write_pair(pairs, f"q{seed}", 50 + seed)
    commands = [
        starfx_run_command(
            str(pairs), "-j", "1", "--quiet", out=tmp_path / out, cache=tmp_path / "cache"
        )
        for out in ("one", "two")
    ]
    processes = [subprocess.Popen(command, cwd=tmp_path) for command in commands]
    assert [process.wait() for process in processes] == [0, 0]
    assert _outputs(tmp_path / "one") == _outputs(tmp_path / "two")
    for name in ("q0", "q1"):
        records = [
            json.loads((tmp_path / out / f"{name}.json").read_text())["nodes"]
            for out in ("one", "two")
        ]
        for node in records[0]:
            computed = [not record[node]["cached"] for record in records]
            # The render makes each folder's result file (its image is not cached): both run
            # it, and the second says why.
            assert computed.count(True) == (2 if node == "render" else 1), (name, node)
        assert ["rebuilt" in record["render"] for record in records].count(True) == 1


def test_exif_orientation_is_processed_upright_and_written_back_the_same_way(tmp_path: Path):
    scene = night_scene(**SMALL, seed=60)
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    # A portrait phone shot: the camera stores the pixels sideways and tags Orientation 6.
    # (Here the "upright" scene is landscape; stored turned, it shows upright only via the tag.)
    stored = {
        side: np.ascontiguousarray(np.rot90(image, k=1))
        for side, image in (("L", scene.base), ("R", scene.match))
    }
    for side, pixels in stored.items():
        # Full chroma, top quality: 4:2:0 would bleed the glow's colour into 3-px lamp cores.
        meta = {"Orientation": 6, "jpeg:subsampling": "4:4:4", "CompressionQuality": 100}
        write_image(pairs / f"phone_{side}.jpg", pixels, meta)
    assert upright(read_image(pairs / "phone_L.jpg").pixels, 6).shape == scene.base.shape

    def phone_run(out: str, *settings: str):
        """The pair rendered into ``out``, its result checked: turned as the tag expects."""
        done = run_starfx(
            str(pairs),
            "--quiet",
            "--set",
            "highlights.clip_level=0.97",
            *settings,
            out=tmp_path / out,
            cache=tmp_path / "cache",
        )
        assert done.returncode == 0, done.stderr
        result = read_image(tmp_path / out / "phone.jpg")
        assert result.attributes["Orientation"] == 6
        assert result.pixels.shape == stored["L"].shape, "stored the way the tag expects"
        return done

    run = phone_run("out")
    found = run.manifest("phone")["highlights"]
    assert len(found) == len(scene.lamps)
    for lamp in scene.lamps:
        nearest = min(found, key=lambda h: np.hypot(h["x"] - lamp.x, h["y"] - lamp.y))
        assert np.hypot(nearest["x"] - lamp.x, nearest["y"] - lamp.y) < 2.0
    # A render rerun takes the base's decoded pixels from the cache: turned the same way.
    rerun = phone_run("rerun", "--set", "render.strength=1.5")
    assert [n for n, cached in rerun.cached("phone").items() if not cached] == ["render"]
    assert rerun.manifest("phone")["highlights"] == found


def test_rgba_no_highlight_and_textureless_pairs_render_and_say_what_happened(tmp_path: Path):
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    scene = night_scene(**SMALL, seed=70)
    alpha = np.full((*scene.base.shape[:2], 1), 255, np.uint8)
    write_image(pairs / "rgba_L.png", np.concatenate([scene.base, alpha], axis=2))
    write_image(pairs / "rgba_R.png", np.concatenate([scene.match, alpha], axis=2))
    dim = (scene.base * 0.5).astype(np.uint8)  # nothing is blown out any more
    write_image(pairs / "dim_L.png", dim)
    write_image(pairs / "dim_R.png", (scene.match * 0.5).astype(np.uint8))
    flat = flat_lamp_image()
    write_image(pairs / "flat_L.png", flat)
    write_image(pairs / "flat_R.png", flat)
    run = run_starfx(str(pairs), "--quiet", out=tmp_path / "out", cache=tmp_path / "cache")
    assert run.returncode == 0, run.stderr
    assert len(run.manifest("rgba")["highlights"]) == len(scene.lamps)
    dim_manifest = run.manifest("dim")
    assert dim_manifest["highlights"] == []
    assert any("result is unchanged" in warning for warning in dim_manifest["warnings"])
    assert np.array_equal(read_image(tmp_path / "out" / "dim.png").pixels, dim)
    assert "dim: warning: highlights: no star-capable highlight" in run.stderr
    flat_manifest = run.manifest("flat")
    assert any("stars are sized without depth" in w for w in flat_manifest["warnings"])
    assert len(flat_manifest["highlights"]) == 1 and flat_manifest["highlights"][0]["luminance"] > 0


def test_cache_ls_and_gc_least_recently_used_first(tmp_path: Path):
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    _write_pair(pairs, "old", 80)
    cache = tmp_path / "cache"
    run_starfx(str(pairs), "--quiet", out=tmp_path / "out", cache=cache)
    old_keys = {
        r["key"] for r in json.loads((tmp_path / "out" / "old.json").read_text())["nodes"].values()
    }
    time.sleep(1.1)  # entries' last-use times are file times
    run_starfx(
        str(pairs),
        "--quiet",
        "--keep-decoded",
        "--set",
        "render.strength=2.0",
        out=tmp_path / "new",
        cache=cache,
    )
    new_render = json.loads((tmp_path / "new" / "old.json").read_text())["nodes"]["render"]["key"]

    def starfx_cache(*args: str) -> subprocess.CompletedProcess:
        command = [sys.executable, "-m", "starfx", "cache", *args, "--cache", str(cache)]
        return subprocess.run(command, capture_output=True, text=True)

    listing = starfx_cache("ls")
    # The nodes of both runs (the render twice) and the decoded base image the second kept.
    assert listing.returncode == 0 and f"{len(old_keys) + 2} entries" in listing.stdout
    assert listing.stdout.splitlines()[-2].startswith(new_render[:16]), "most recent last"
    assert "base (decoded)" in listing.stdout
    entry_sizes = [line.split() for line in listing.stdout.splitlines()[:-1]]
    assert len(entry_sizes) == len(old_keys) + 2
    for folder in (cache / "entries").glob("*/*"):  # as if the runs were an hour ago: gc
        os.utime(folder, (time.time() - 3600,) * 2)  # keeps what a run may be reading
    gc = starfx_cache("gc", "--max-size", "1")
    assert gc.returncode == 0 and f"removed {len(old_keys) + 2} entries" in gc.stderr
    assert "0 entries" in starfx_cache("ls").stdout
    assert starfx_cache("gc", "--max-size", "lots").returncode == 2
