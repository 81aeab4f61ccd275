"""Timings of the default pipeline against the paper's naive pipeline: cold, warm, cached, batch.

The pairs come from the demo generator (``starfx.synthetic.night_scene``), written as PNG like
the demo; making them is not timed. Every figure is measured in a fresh process, the way a
``starfx run`` meets it (libraries imported, nothing else warm), and is the median of
``--repeat`` runs (the reference only once when a run takes over ``SLOW_REFERENCE_SECONDS``);
its peak RSS is that of the largest process, worker processes included.

- reference: the paper's Sect. 3 as a direct implementation at full resolution (ORB,
  brute-force kNN with Eq. 3, RANSAC F, Hartley's rectification, SGBM over 0.15 x width,
  inverse warp, joint bilateral filter of diameter 9), on decoded pixels: no file IO;
- cold: the default pipeline through the engine (``run_shoot``) into an empty
  cache and output folder, with ``starfx run``'s default ``-j`` (all cores): hashing,
  decoding, every node, the cache, the result and manifest;
- cached: the same run again: every node cached, the result already in place;
- warm: then again with one render param changed (only ``render`` recomputes);
- batch: ``--batch`` pairs into an empty cache with ``-j 1`` (one core) and ``-j 2``;
- CLI: ``starfx run`` as a whole process, as a user meets it (start-up, imports, the run, the
  contact sheet), cold, fully cached and warm, against the reference run as a whole process
  too (a new Python that reads the pair and runs it), interleaved with the figures above;
  ``starfx --version`` likewise;
- PNG: writing the first size's result with OpenImageIO's writer (libpng) and with starfx's
  encoder, on one core and on two;
- tune: ``starfx tune``'s preview after a slider change, over HTTP as the page asks for it,
  for the demo scene at 1600 px on the long side (its pair opened first, not timed): the
  median of ``TUNE_CHANGES`` changes, each on top of the ones before;
- shoot: ``--shoot-pairs`` pairs of ``SHOOT_SIZE`` as a camera gives them (the demo
  generator's, with Gaussian sensor noise added and written as JPEG quality 95), run by
  whole ``starfx run`` processes at the default ``-j``: cold, fully cached, and warm after a
  render change, against the reference on one of its pairs, timed in the same bench.

Cold runs also measure the cache they leave: its bytes against the pairs' files. The rows,
their ratios, the tables and the targets are ``starfx.evaluation.bench_table``'s.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import OpenImageIO as oiio
from joblib.externals.loky import get_reusable_executor

from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.imaging.imageio import read_image, write_image
from starfx.engine.run.runner import ALL_CORES, RunOptions, run_shoot
from starfx.engine.shoot.pairs import Pair, discover_pairs
from starfx.engine.store.atomic import write_json
from starfx.engine.store.cache import Cache
from starfx.evaluation import add_pipeline_options
from starfx.evaluation.bench_table import (
    CACHED,
    CLI_CACHED,
    CLI_COLD,
    CLI_REFERENCE,
    CLI_WARM,
    COLD,
    REFERENCE,
    SHOOT_CACHED,
    SHOOT_COLD,
    SHOOT_REFERENCE,
    SHOOT_WARM,
    STARTUP,
    TUNE,
    VERSION,
    WARM,
    WARM_CHANGE,
    Figure,
    batch_name,
    cli_targets,
    median_figure,
    node_table,
    png_name,
    relate,
    shoot_targets,
    table,
    targets,
)
from starfx.synthetic import night_scene
from starfx.tune.server import TOKEN_HEADER, TuneServer
from starfx.tune.session import TuneSession

SIZES = ((2400, 1600), (6000, 4000))
QUICK_SIZES = ((600, 400), (900, 600))
BATCH_PAIRS, QUICK_BATCH_PAIRS = 8, 2
SLOW_REFERENCE_SECONDS = 20.0  # a reference slower than this (6000 x 4000: ~80 s) runs once
# The shoot: pairs as a camera writes them, JPEG at quality 95 with the sensor's noise (the
# demo generator's own, and Gaussian noise of SENSOR_NOISE_LEVELS on 8 bits, seeded per pair).
SHOOT_SIZE, SHOOT_PAIRS = (6000, 4000), 6
QUICK_SHOOT_SIZE, QUICK_SHOOT_PAIRS = (640, 480), 2
SHOOT_JPEG_QUALITY = 95
SENSOR_NOISE_LEVELS = 3.0
_SPAWN = multiprocessing.get_context("spawn")


# --- the reference: the paper's depth pipeline written directly ----------------------------


def naive_paper_depth(base: np.ndarray, match: np.ndarray) -> dict[str, float]:
    """Seconds per step of the paper's Sect. 3, done directly at full resolution.

    ORB features; brute-force kNN (k = 2) filtered by Eq. (3) (T_distance 0.8, T_cross,x
    0.15 N_cols, T_cross,y 0.01 N_rows); F by RANSAC; H_b, H_m by Hartley's uncalibrated
    rectification; SGBM on the rectified pair over 0.15 N_cols disparities; the disparity map
    warped back by H_b^-1 and smoothed by a joint bilateral filter of diameter 9 guided by the
    base image.
    """
    steps: dict[str, float] = {}
    started = time.perf_counter()

    def lap(step: str) -> None:
        nonlocal started
        now = time.perf_counter()
        steps[step] = now - started
        started = now

    height, width = base.shape[:2]
    base_gray, match_gray = (cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) for image in (base, match))
    orb = cv2.ORB_create(nfeatures=5000)
    base_keypoints, base_descriptors = orb.detectAndCompute(base_gray, None)
    match_keypoints, match_descriptors = orb.detectAndCompute(match_gray, None)
    lap("ORB")
    knn = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(base_descriptors, match_descriptors, k=2)
    pairs = [
        (base_keypoints[best.queryIdx].pt, match_keypoints[best.trainIdx].pt)
        for best, second in (c for c in knn if len(c) == 2)
        if best.distance < 0.8 * second.distance
    ]
    points = np.array(pairs, np.float64).reshape(-1, 4)
    offset = np.abs(points[:, :2] - points[:, 2:])
    points = points[(offset[:, 0] < 0.15 * width) & (offset[:, 1] < 0.01 * height)]
    fundamental, inliers = cv2.findFundamentalMat(
        points[:, :2], points[:, 2:], cv2.FM_RANSAC, 1.0, 0.999
    )
    inliers = inliers.ravel() > 0
    _, base_h, match_h = cv2.stereoRectifyUncalibrated(
        points[inliers, :2], points[inliers, 2:], fundamental, (width, height)
    )
    lap("kNN, Eq. 3, RANSAC F, rectification")
    rectified_base = cv2.warpPerspective(base_gray, base_h, (width, height))
    rectified_match = cv2.warpPerspective(match_gray, match_h, (width, height))
    block = 5
    matcher = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=16 * int(np.ceil(0.15 * width / 16)),
        blockSize=block,
        P1=8 * 3 * block**2,
        P2=32 * 3 * block**2,
        disp12MaxDiff=1,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=2,
    )
    rectified = matcher.compute(rectified_base, rectified_match).astype(np.float32) / 16.0
    lap("rectify and SGBM")
    disparity = cv2.warpPerspective(
        rectified, base_h, (width, height), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
    )
    cv2.ximgproc.jointBilateralFilter(base.astype(np.float32), disparity, 9, 25.0, 9.0)
    lap("inverse warp, joint bilateral filter")
    return steps


# --- the figures, each measured in its own process ------------------------------------------


@dataclass(frozen=True)
class Workspace:
    pairs: Path  # the generated pairs: PAIRS/WxH/NAME_L.png, the shoot's PAIRS/shoot-WxH/*.jpg
    runs: Path  # caches and output folders


def pair_folder(workspace: Workspace, size: tuple[int, int], shoot: bool = False) -> Path:
    return workspace.pairs / f"{'shoot-' if shoot else ''}{size[0]}x{size[1]}"


def _write_pair(folder: Path, width: int, height: int, seed: int, shoot: bool = False) -> float:
    """Write the demo generator's pair ``seed`` into ``folder``, as PNG or (``shoot``) as a
    camera's JPEG with sensor noise; seconds it took."""
    started = time.perf_counter()
    scene = night_scene(width, height, seed=seed)
    if shoot:
        noise = np.random.default_rng(seed)
        for side, image in (("L", scene.base), ("R", scene.match)):
            write_image(
                folder / f"street{seed}_{side}.jpg",
                with_sensor_noise(image, noise),
                {"Compression": f"jpeg:{SHOOT_JPEG_QUALITY}"},
            )
    else:
        write_image(folder / f"street{seed}_L.png", scene.base)
        write_image(folder / f"street{seed}_R.png", scene.match)
    return time.perf_counter() - started


def with_sensor_noise(image: np.ndarray, generator: np.random.Generator) -> np.ndarray:
    """The 8-bit image with Gaussian noise of ``SENSOR_NOISE_LEVELS`` levels added."""
    noisy = generator.standard_normal(image.shape, dtype=np.float32)
    noisy *= SENSOR_NOISE_LEVELS
    noisy += image
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def _pairs(
    workspace: Workspace, size: tuple[int, int], count: int, shoot: bool = False
) -> list[Pair]:
    return discover_pairs([pair_folder(workspace, size, shoot)]).pairs[:count]


def reference_figure(
    workspace: Workspace, size: tuple[int, int], shoot: bool = False
) -> dict[str, Any]:
    """The reference on the first pair of the size (of the shoot's, with ``shoot``)."""
    pair = _pairs(workspace, size, 1, shoot)[0]
    base, match = (read_image(path).pixels[:, :, :3] for path in (pair.base, pair.match))
    steps = naive_paper_depth(base, match)
    return {"seconds": sum(steps.values()), "pairs": 1, "steps": steps}


# The processes run as an installed starfx does: pip compiles a package's bytecode when it
# installs it, so a user's Python never compiles starfx's sources. Here Python may keep its
# bytecode (a PYTHONDONTWRITEBYTECODE of the environment would have every process compile
# every module again: about 60 ms); the median of the runs is of runs that find it.
_PROCESS_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def _process(command: list[str], **kwargs: Any) -> None:
    subprocess.run(command, check=True, env=_PROCESS_ENV, **kwargs)


def startup_figure() -> dict[str, Any]:
    """A new Python importing starfx's command line: paid once per ``starfx run``."""
    started = time.perf_counter()
    _process([sys.executable, "-c", "import starfx.cli"])
    return {"seconds": time.perf_counter() - started, "pairs": 1}


def engine_figure(
    workspace: Workspace,
    size: tuple[int, int],
    count: int,
    run_name: str,
    jobs: int,
    overrides: list[str],
) -> dict[str, Any]:
    """``count`` pairs of ``size`` through the engine into the cache and folder ``run_name``."""
    pairs = _pairs(workspace, size, count)
    folder = workspace.runs / run_name
    started = time.perf_counter()
    pipeline = load_pipeline("default", overrides)
    cache = Cache(folder / "cache")
    shoot = run_shoot(pairs, pipeline, cache, folder / "out", RunOptions(jobs))
    manifests, plan_seconds = shoot.manifests, shoot.plan_seconds
    seconds = time.perf_counter() - started
    if jobs > 1:
        # joblib keeps its workers for reuse: stopped, they are reaped and their peak RSS counts.
        get_reusable_executor().shutdown(wait=True)
    return {
        "seconds": seconds,
        "pairs": len(pairs),
        "plan_seconds": plan_seconds,
        **_run_detail(manifests, folder / "cache"),
    }


def _run_detail(manifests: list[dict[str, Any]], cache: Path) -> dict[str, Any]:
    """What a run's manifests and cache tell: the median pair's seconds and each node's, the
    nodes any pair computed, the cache's bytes and the pairs' files' bytes."""
    failed = [f"{m['pair']}: {m['error']}" for m in manifests if m["status"] != "ok"]
    if failed:
        raise RuntimeError(f"bench pairs failed: {failed}")
    nodes = list(manifests[0]["nodes"])
    return {
        "cache_bytes": _folder_bytes(cache),
        "input_bytes": sum(Path(m[side]).stat().st_size for m in manifests for side in SIDES),
        "pair_seconds": statistics.median(m["seconds"] for m in manifests),
        "nodes": {
            node: statistics.median(m["nodes"][node]["seconds"] for m in manifests)
            for node in nodes
        },
        "computed": [
            node for node in nodes if any(not m["nodes"][node]["cached"] for m in manifests)
        ],
    }


SIDES = ("base", "match")


def _folder_bytes(folder: Path) -> int:
    return sum(path.stat().st_size for path in folder.rglob("*") if path.is_file())


def cli_figure(
    workspace: Workspace,
    size: tuple[int, int],
    run_name: str,
    changes: list[str],
    shoot: bool = False,
) -> dict[str, Any]:
    """``starfx run`` as a process of its own at the default ``-j``, with its sheets: of the
    size's first pair, or (``shoot``) of the shoot's folder."""
    if shoot:
        inputs = [pair_folder(workspace, size, shoot)]
    else:
        pair = _pairs(workspace, size, 1)[0]
        inputs = [pair.base, pair.match]
    folder = workspace.runs / run_name
    command = [sys.executable, "-m", "starfx", "run", "--quiet", *map(str, inputs)]
    command += ["-o", str(folder / "out"), "--cache", str(folder / "cache")]
    command += [arg for change in changes for arg in ("--set", change)]
    started = time.perf_counter()
    _process(command, stdout=subprocess.DEVNULL)
    seconds = time.perf_counter() - started
    run = json.loads((folder / "out" / "run.json").read_text())
    manifests = [json.loads((folder / "out" / f"{name}.json").read_text()) for name in run["pairs"]]
    return {
        "seconds": seconds,
        "pairs": len(manifests),
        "jobs": ALL_CORES,
        **_run_detail(manifests, folder / "cache"),
    }


def reference_process_figure(workspace: Workspace, size: tuple[int, int]) -> dict[str, Any]:
    """The reference as a process of its own: a new Python reads the pair and runs it."""
    pair = _pairs(workspace, size, 1)[0]
    code = "import sys; from starfx.evaluation.bench import reference_main; reference_main()"
    started = time.perf_counter()
    _process([sys.executable, "-c", code, str(pair.base), str(pair.match)])
    return {"seconds": time.perf_counter() - started, "pairs": 1}


def reference_main() -> None:
    """The reference process: ``python -c ... BASE MATCH``."""
    base, match = (read_image(path).pixels[:, :, :3] for path in sys.argv[1:3])
    naive_paper_depth(base, match)


def version_figure() -> dict[str, Any]:
    started = time.perf_counter()
    _process([sys.executable, "-m", "starfx", "--version"], capture_output=True)
    return {"seconds": time.perf_counter() - started, "pairs": 1}


def png_figure(workspace: Workspace, size: tuple[int, int], writer: str, cores: int) -> dict:
    """Writing the size's first base image as PNG: ``oiio`` (libpng) or ``starfx``."""
    pixels = read_image(_pairs(workspace, size, 1)[0].base).pixels
    target = workspace.runs / f"png-{writer}-{cores}.png"
    target.parent.mkdir(parents=True, exist_ok=True)
    cv2.setNumThreads(cores)
    started = time.perf_counter()
    if writer == "oiio":
        spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], pixels.shape[2], oiio.UINT8)
        spec.attribute("png:compressionLevel", 1)
        spec.attribute("png:filter", 0x10)  # Sub, as starfx's encoder
        output = oiio.ImageOutput.create(str(target))
        output.open(str(target), spec)
        output.write_image(pixels)
        output.close()
    else:
        write_image(target, pixels)
    return {"seconds": time.perf_counter() - started, "pairs": 1, "bytes": target.stat().st_size}


TUNE_SIZE = (1600, 1066)  # the demo scene at 1600 px on the long side
# A photographer's ten slider moves, each on top of the last: render, luminance, colour and
# highlight params (a highlight param recomputes every look node).
TUNE_CHANGES = (
    ("render", "size_fraction", 0.32),
    ("render", "size_fraction", 0.34),
    ("render", "strength", 1.2),
    ("luminance", "c_intensity", 1.2),
    ("luminance", "c_intensity", 1.4),
    ("luminance", "compression", 0.5),
    ("color", "neighbourhood_factor", 1.8),
    ("highlights", "min_glow", 0.12),
    ("render", "strength", 1.4),
    ("render", "size_fraction", 0.36),
)


def tune_figure(workspace: Workspace) -> dict[str, Any]:
    """``starfx tune``'s previews after ``TUNE_CHANGES``, each over HTTP as the page asks."""
    folder = workspace.runs / "tune"
    shoot = folder / "shoot"
    shoot.mkdir(parents=True, exist_ok=True)
    _write_pair(shoot, *TUNE_SIZE, 0)
    pair = discover_pairs([shoot]).pairs[0]
    session = TuneSession([pair], load_pipeline("default"), Cache(folder / "cache"), folder / "out")
    server = TuneServer(session, "127.0.0.1", 0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    params: dict[str, dict[str, Any]] = {}
    seconds, computed = [], []
    try:
        _tune_preview(server, pair.name, params)  # opens the pair: its depth computed once
        for node, param, value in TUNE_CHANGES:
            params[node] = {**params.get(node, {}), param: value}
            started = time.perf_counter()
            answer = _tune_preview(server, pair.name, params)
            seconds.append(time.perf_counter() - started)
            computed.append(answer["computed"])
    finally:
        server.shutdown()
        server.server_close()
    return {
        "seconds": statistics.median(seconds),
        "pairs": 1,
        "changes": seconds,
        "slowest": max(seconds),
        "computed": computed,
    }


def _tune_preview(server: TuneServer, pair: str, params: dict) -> dict[str, Any]:
    body = json.dumps({"pair": pair, "params": params, "lights": []}).encode()
    request = urllib.request.Request(
        f"http://127.0.0.1:{server.port}/api/preview",
        data=body,
        headers={TOKEN_HEADER: server.token, "Content-Type": "application/json"},
    )
    with urllib.request.urlopen(request, timeout=600) as answer:
        return json.load(answer)


def _peak_rss_bytes() -> int:
    """The larger peak RSS of this process and of its largest reaped child process."""
    processes = (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
    return 1024 * max(resource.getrusage(who).ru_maxrss for who in processes)


def _child(connection: Any, figure: Callable[..., dict], args: tuple) -> None:
    try:
        result = figure(*args)
        result["peak_rss_bytes"] = _peak_rss_bytes()
        connection.send(result)
    except Exception as error:  # reported by the parent, which stops the bench
        connection.send({"error": f"{type(error).__name__}: {error}"})


def in_fresh_process(figure: Callable[..., dict], *args: Any) -> dict[str, Any]:
    """``figure(*args)`` run in a new Python process; its result and peak RSS."""
    receiver, sender = _SPAWN.Pipe(duplex=False)
    process = _SPAWN.Process(target=_child, args=(sender, figure, args))
    process.start()
    result = receiver.recv()
    process.join()
    if "error" in result:
        raise RuntimeError(f"{figure.__name__}: {result['error']}")
    return result


def measure(
    workspace: Workspace,
    sizes: tuple,
    batch: int,
    shoot_size: tuple[int, int],
    repeat: int,
    overrides: list[str],
) -> list[Figure]:
    """Every figure ``repeat`` times, the repeats interleaved (reference, cold, cached, warm,
    then the batches, the processes and the shoot), so a machine that gets busier slows alike
    the figures compared; a line on stderr as each is measured."""
    results: dict[tuple[str, tuple[int, int]], list[dict]] = {}

    def record(name: str, size: tuple[int, int], figure: Callable[..., dict], *args) -> None:
        result = in_fresh_process(figure, *args)
        runs = results.setdefault((name, size), [])
        runs.append(result)
        print(
            f"starfx bench: run {len(runs)} of {repeat}: {name}, {size[0]}x{size[1]}:"
            f" {result['seconds']:.3f} s",
            file=sys.stderr,
            flush=True,
        )

    def reference(name: str, size: tuple[int, int], shoot: bool = False) -> None:
        if all(r["seconds"] < SLOW_REFERENCE_SECONDS for r in results.get((name, size), [])):
            record(name, size, reference_figure, workspace, size, shoot)

    def reruns(cold: str, cached: str, warm: str) -> tuple[tuple[str, list[str]], ...]:
        """Cold, the same run again, then with ``WARM_CHANGE``: each row with its changes."""
        return (cold, overrides), (cached, overrides), (warm, overrides + [WARM_CHANGE])

    for run in range(repeat):
        record(STARTUP, sizes[0], startup_figure)
        for size in sizes:
            reference(REFERENCE, size)
            folder = f"{size[0]}x{size[1]}-single-{run}"
            for name, changes in reruns(COLD, CACHED, WARM):
                record(name, size, engine_figure, workspace, size, 1, folder, ALL_CORES, changes)
        for jobs in (1, 2):
            args = (workspace, sizes[0], batch, f"batch-j{jobs}-{run}", jobs, overrides)
            record(batch_name(batch, jobs), sizes[0], engine_figure, *args)
        size, folder = sizes[0], f"cli-{run}"
        record(VERSION, size, version_figure)
        record(CLI_REFERENCE, size, reference_process_figure, workspace, size)
        for name, changes in reruns(CLI_COLD, CLI_CACHED, CLI_WARM):
            record(name, size, cli_figure, workspace, size, folder, changes)
        for writer in ("oiio", "starfx"):
            for cores in (1, 2):
                record(png_name(writer, cores), size, png_figure, workspace, size, writer, cores)
        record(TUNE, TUNE_SIZE, tune_figure, workspace)
        reference(SHOOT_REFERENCE, shoot_size, shoot=True)
        for name, changes in reruns(SHOOT_COLD, SHOOT_CACHED, SHOOT_WARM):
            record(
                name, shoot_size, cli_figure, workspace, shoot_size, f"shoot-{run}", changes, True
            )
    figures = [median_figure(*key, runs) for key, runs in results.items()]
    relate(figures)
    return figures


def make_pairs(
    workspace: Workspace, sizes: tuple, batch: int, shoot: tuple[tuple[int, int], int]
) -> dict[str, float]:
    """Generate the pairs two at a time (``shoot``: its size and its number of pairs); seconds
    per pair for each size and for the shoot."""
    shoot_size, shoot_pairs = shoot
    jobs = [(sizes[0], seed, False) for seed in range(batch)]
    jobs += [(size, 0, False) for size in sizes[1:]]
    jobs += [(shoot_size, seed, True) for seed in range(shoot_pairs)]
    folders = [pair_folder(workspace, size, in_shoot) for size, _, in_shoot in jobs]
    for folder in folders:
        folder.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(2, mp_context=_SPAWN) as pool:
        seconds = list(
            pool.map(
                _write_pair,
                folders,
                [size[0] for size, _, _ in jobs],
                [size[1] for size, _, _ in jobs],
                [seed for _, seed, _ in jobs],
                [in_shoot for _, _, in_shoot in jobs],
            )
        )
    per_size: dict[str, list[float]] = {}
    for (size, _, in_shoot), spent in zip(jobs, seconds, strict=True):
        label = f"{'shoot ' if in_shoot else ''}{size[0]}x{size[1]}"
        per_size.setdefault(label, []).append(spent)
    return {label: statistics.median(spent) for label, spent in per_size.items()}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--quick", action="store_true", help="small sizes, 2 pairs, one run: a smoke test"
    )
    parser.add_argument("--repeat", type=int, help="runs per figure, the median kept (default 3)")
    parser.add_argument(
        "--shoot-pairs",
        type=int,
        metavar="N",
        help=f"pairs in the shoot (default {SHOOT_PAIRS} of {SHOOT_SIZE[0]}x{SHOOT_SIZE[1]};"
        f" --quick: {QUICK_SHOOT_PAIRS} of {QUICK_SHOOT_SIZE[0]}x{QUICK_SHOOT_SIZE[1]})",
    )
    add_pipeline_options(parser, pipeline=False)
    parser.add_argument("--work", type=Path, help="keep pairs and runs here (default: a temp dir)")
    parser.add_argument("--json", type=Path, help="also write the figures as JSON")


def run(args: argparse.Namespace) -> int:
    sizes = QUICK_SIZES if args.quick else SIZES
    batch = QUICK_BATCH_PAIRS if args.quick else BATCH_PAIRS
    repeat = args.repeat or (1 if args.quick else 3)
    shoot_size = QUICK_SHOOT_SIZE if args.quick else SHOOT_SIZE
    shoot_pairs = args.shoot_pairs or (QUICK_SHOOT_PAIRS if args.quick else SHOOT_PAIRS)
    root = args.work or Path(tempfile.mkdtemp(prefix="starfx-bench-"))
    workspace = Workspace(root / "pairs", root / "runs")
    try:
        print("starfx bench: making the pairs (not timed)", file=sys.stderr, flush=True)
        generation = make_pairs(workspace, sizes, batch, (shoot_size, shoot_pairs))
        shutil.rmtree(workspace.runs, ignore_errors=True)
        figures = measure(workspace, sizes, batch, shoot_size, repeat, args.overrides)
    finally:
        if args.work is None:
            shutil.rmtree(root, ignore_errors=True)
    print(
        f"starfx bench: {os.cpu_count()} cores, median of {repeat} run(s) per figure;"
        " pairs by the demo generator, PNG, the shoot's JPEG q"
        f"{SHOOT_JPEG_QUALITY} with Gaussian noise of {SENSOR_NOISE_LEVELS:g} levels (not timed: "
        + ", ".join(f"{label} {s:.1f} s per pair" for label, s in generation.items())
        + ")"
    )
    print(table(figures))
    print()
    print(node_table(figures))
    checked = cli_targets(figures) + shoot_targets(figures) if args.quick else targets(figures)
    if checked:
        print()
        print(f"{'target':44} {'measured':24} met")
        for row in checked:
            print(f"{row['target']:44} {row['measured']:24} {'yes' if row['met'] else 'NO'}")
    if args.json is not None:
        document = {
            "cores": os.cpu_count(),
            "repeat": repeat,
            "generation_seconds_per_pair": generation,
            "shoot": {
                "size": list(shoot_size),
                "pairs": shoot_pairs,
                "jpeg_quality": SHOOT_JPEG_QUALITY,
                "noise_levels": SENSOR_NOISE_LEVELS,
            },
            "figures": [{**asdict(f), "per_pair": f.per_pair} for f in figures],
            "targets": checked,
        }
        write_json(args.json, document)
    return 0
