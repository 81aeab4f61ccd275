"""Running a pipeline over pairs: plan keys in the parent, compute misses in joblib workers.

For each pair the parent hashes the two images and derives every node's key; a pair with nothing
to compute is finished in the parent (no worker is started for it), the others go to joblib
(local loky processes or a dask cluster). ``run_shoot`` is the front door: the command line,
``compare`` and the bench all run pairs through it.
"""

from __future__ import annotations

import itertools
import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from starfx.engine.graph.pipeline import Pipeline
from starfx.engine.run.execution import execute_pair, finished_already
from starfx.engine.run.memory import keep_freed_memory
from starfx.engine.run.planning import PairFiles, PairPlan, final_image_node, plan_pair
from starfx.engine.shoot.names import DEFAULT_RESULT_NAME
from starfx.engine.shoot.pairs import RUN_SUMMARY, Pair
from starfx.engine.store.artifacts import to_json
from starfx.engine.store.atomic import remove_orphans, write_json
from starfx.engine.store.cache import Cache
from starfx.errors import ConfigError

ALL_CORES = os.cpu_count() or 1  # the default -j
# What a run does with each pair after it, in the pair's own worker (the contact sheet): given
# the manifest, the output folder and the photos ``execute_pair`` held (its ``photos``), the
# error line of a file it could not write, or None.
PairFinish = Callable[[dict[str, Any], Path, dict[str, Any]], "str | None"]


def run_pairs(
    plans: list[PairPlan],
    cache: Cache,
    out_dir: Path,
    n_jobs: int,
    progress: bool,
    files: PairFiles,
    scheduler: str | None = None,
    bar: Any = None,
    finish: PairFinish | None = None,
) -> tuple[list[dict[str, Any]], list[str]]:
    """Run every planned pair, then ``finish`` it where it ran; return their manifests in the
    order of ``plans``, and the errors ``finish`` gave.

    Pairs with nothing to compute (``finished_already``) finish here; the others, those with
    only a result to render again among them, run in joblib workers: local (loky) processes,
    or with ``scheduler`` the workers of that dask.distributed cluster, which must see the
    cache and output folders at the same paths.
    """
    if scheduler is None:
        keep_freed_memory()
    out_dir.mkdir(parents=True, exist_ok=True)
    for folder in (out_dir, cache.root / "staging"):
        remove_orphans(folder)
    finished = [finished_already(plan, out_dir, files, cache.root) for plan in plans]
    to_compute = [plan for plan, done in zip(plans, finished, strict=True) if not done]
    manifests: dict[str, dict[str, Any]] = {}
    errors: dict[str, str | None] = {}
    with _counting(progress, bar, plans) as counter:
        cached = (
            _finished(plan, cache.root, out_dir, min(n_jobs, ALL_CORES), files, finish)
            for plan, done in zip(plans, finished, strict=True)
            if done
        )
        computed = _computed(to_compute, cache, out_dir, n_jobs, files, scheduler, finish)
        for manifest, error in itertools.chain(cached, computed):
            manifests[manifest["pair"]], errors[manifest["pair"]] = manifest, error
            counter.update()
    order = [plan.pair.name for plan in plans]
    return [manifests[name] for name in order], [errors[n] for n in order if errors[n]]


@contextmanager
def _counting(progress: bool, bar: Any, plans: list[PairPlan]) -> Iterator[Any]:
    """The bar that counts the pairs done: ``bar`` when given (a caller's, as compare's over
    all its variants), else a new one, hidden unless ``progress``, counting pairs, lone shots
    (``shot``) or, of a mix, results."""
    if bar is not None:
        yield bar
        return
    if not progress:
        yield _Unseen()
        return
    from tqdm import tqdm  # only for a bar shown: its import takes 40 ms of a cached rerun

    lone = sum(plan.pair.lone for plan in plans)
    unit = "pair" if not lone else "shot" if lone == len(plans) else "result"
    with tqdm(total=len(plans), unit=unit, desc="starfx") as bar:
        yield bar


class _Unseen:
    """The bar of a run without one: counts nothing."""

    def update(self, count: int = 1) -> None:
        pass


def _computed(
    plans: list[PairPlan],
    cache: Cache,
    out_dir: Path,
    n_jobs: int,
    files: PairFiles,
    scheduler: str | None,
    finish: PairFinish | None,
) -> Iterator[tuple[dict[str, Any], str | None]]:
    """The pairs with work to do, as they finish: each one's manifest and ``finish``'s error."""
    if scheduler is not None:
        yield from _on_dask(plans, cache, out_dir, files, scheduler, finish)
        return
    # -j N is the run's core budget: up to N pairs at once, each worker's threads (OpenCV's,
    # the pair's decoding, the PNG deflate) sharing what the pairs leave.
    workers = max(1, min(n_jobs, len(plans)))
    threads = max(1, min(n_jobs, ALL_CORES) // workers)
    if workers == 1:
        for plan in plans:
            yield _finished(plan, cache.root, out_dir, threads, files, finish)
        return
    from joblib import Parallel, delayed  # only here: a lone pair's run does without it (50 ms)

    parent = os.getpid()
    yield from Parallel(n_jobs=workers, return_as="generator_unordered")(
        delayed(_in_worker)(parent, p, cache.root, out_dir, threads, files, finish) for p in plans
    )


def _finished(
    plan: PairPlan,
    cache_root: Path,
    out_dir: Path,
    cores: int,
    files: PairFiles,
    finish: PairFinish | None,
) -> tuple[dict[str, Any], str | None]:
    """``execute_pair``, then ``finish`` in the same process: its manifest and finish's error."""
    if finish is None:
        return execute_pair(plan, cache_root, out_dir, cores, files), None
    photos: dict[str, Any] = {}
    manifest = execute_pair(plan, cache_root, out_dir, cores, files, photos)
    return manifest, finish(manifest, out_dir, photos)


def _in_worker(parent: int, *args: Any) -> tuple[dict[str, Any], str | None]:
    """``_finished`` in a loky worker that ends itself when the run that started it ends:
    a run killed (even by SIGKILL) must not leave workers writing the remaining pairs."""
    _watch_parent(parent)
    keep_freed_memory()
    return _finished(*args)


_WATCHED: set[int] = set()


def _watch_parent(parent: int) -> None:
    """Once per worker process: a thread that ends the process within ``_WATCH_SECONDS`` of
    its parent's end (the worker is then handed to another parent)."""
    if parent in _WATCHED:
        return
    _WATCHED.add(parent)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(_WATCH_SECONDS)
        os._exit(1)  # the run is gone: nothing of this pair is kept (writes are atomic)

    threading.Thread(target=watch, name="starfx-parent-watch", daemon=True).start()


_WATCH_SECONDS = 0.5


def _on_dask(
    plans: list[PairPlan],
    cache: Cache,
    out_dir: Path,
    files: PairFiles,
    scheduler: str,
    finish: PairFinish | None,
) -> Iterator[tuple[dict[str, Any], str | None]]:
    """The pairs on a dask.distributed cluster through joblib's dask backend."""
    from joblib import Parallel, delayed, parallel_config

    try:
        from distributed import Client
    except ImportError as error:
        raise ConfigError('--scheduler needs dask: pip install "starfx[dask]"') from error
    try:
        client = Client(scheduler, timeout=10)
    except (OSError, TimeoutError) as error:
        raise ConfigError(
            f"--scheduler {scheduler}: cannot reach the scheduler ({error})"
        ) from error
    with client, parallel_config(backend="dask"):
        yield from Parallel(n_jobs=-1, return_as="generator_unordered")(
            delayed(_finished)(p, cache.root, out_dir, 1, files, finish) for p in plans
        )


def _check_cache_writable(plans: list[PairPlan], cache: Cache) -> None:
    """A cache that cannot be written serves a run only when it holds every node the run
    needs: else a ConfigError naming it, before any work."""
    needing = [plan.pair.name for plan in plans if not plan.complete]
    problem = cache.unwritable() if needing else None
    if problem:
        raise ConfigError(
            f"{cache.root}: the cache cannot be written ({problem}), and {len(needing)} pairs"
            f" need nodes it lacks (the first: {needing[0]}): give a writable --cache"
        )


def write_run_summary(
    out_dir: Path,
    pipeline: Pipeline,
    manifests: list[dict[str, Any]],
    skipped: dict[str, str] | None = None,
) -> Path:
    """``OUT/run.json``: each pair's status, error, warnings, seconds, whether it is a lone
    shot and why its two images are a pair (or why the lone shot paired with nothing); and the
    input images skipped, with why."""
    summary = {
        "pipeline": str(pipeline.path),
        "pairs": {
            m["pair"]: {
                "status": m["status"],
                "error": m["error"],
                "warnings": m["warnings"],
                "seconds": m["seconds"],
                "lone": m.get("lone", False),
                "paired_by": m.get("paired_by"),
            }
            for m in manifests
        },
        "skipped": skipped or {},
    }
    path = out_dir / RUN_SUMMARY
    write_json(path, to_json(summary))
    return path


@dataclass(frozen=True)
class RunOptions:
    """How to run a shoot: ``jobs`` cores (one pair on each), a progress bar, the largest image
    accepted, whether the base photos' decoded pixels are kept in the cache (faster warm
    reruns, a larger cache), a dask scheduler's address (None: local loky workers), and the
    folder of the pairs' overrides files (None: none read)."""

    jobs: int = ALL_CORES
    progress: bool = False
    max_megapixels: float | None = None
    scheduler: str | None = None
    keep_decoded: bool = False
    result_format: str = "same"  # planning.RESULT_FORMATS
    finish_pair: PairFinish | None = None  # after each pair, in its worker: the contact sheet
    quality: int | None = None  # a JPEG result's (None: the base photo's)
    result_name: str = DEFAULT_RESULT_NAME  # the result image's name (names.result_name)
    progress_bar: Any = None  # a bar to count the pairs on (compare's, over all variants)
    overrides_dir: Path | None = None  # OVERRIDES/NAME.yaml (starfx.engine.graph.overrides)

    @property
    def pair_files(self) -> PairFiles:
        """How each pair is read and its result written (the run's and its dry run's)."""
        return PairFiles(
            self.max_megapixels,
            self.keep_decoded,
            self.result_format,
            self.quality,
            self.result_name,
        )


@dataclass(frozen=True)
class ShootRun:
    plans: list[PairPlan]
    manifests: list[dict[str, Any]]  # in the order of the pairs
    plan_seconds: float  # hashing the images and deriving the keys
    unwritten: list[str]  # what ``RunOptions.finish_pair`` could not write, one error each


def run_shoot(
    pairs: list[Pair],
    pipeline: Pipeline,
    cache: Cache,
    out_dir: Path,
    options: RunOptions = RunOptions(),
    skipped: dict[str, str] | None = None,
) -> ShootRun:
    """Run ``pipeline`` over ``pairs`` into ``out_dir``: plan every pair, compute what the cache
    lacks, write each result and manifest and the run summary ``run.json`` (with the input
    images ``skipped``: path -> why). A pipeline with no result to write, or result names
    ``options.result_name`` cannot make (``PairFiles.result_names``), is a ConfigError before
    any work."""
    final_image_node(pipeline)
    files = options.pair_files
    files.result_names(pairs)  # a name --name makes that cannot be written: before any work
    started = time.perf_counter()
    with suppress(OSError):  # one that cannot be made is refused below, before any work
        cache.root.mkdir(parents=True, exist_ok=True)  # the photos' keys are recorded in it
    plans = [plan_pair(pair, pipeline, cache, options.overrides_dir) for pair in pairs]
    plan_seconds = time.perf_counter() - started
    _check_cache_writable(plans, cache)
    if not (out_dir / RUN_SUMMARY).is_file():  # marks OUT as an output folder from the start
        write_run_summary(out_dir, pipeline, [], skipped)
    manifests, unwritten = run_pairs(
        plans,
        cache,
        out_dir,
        options.jobs,
        options.progress,
        files,
        options.scheduler,
        options.progress_bar,
        options.finish_pair,
    )
    write_run_summary(out_dir, pipeline, manifests, skipped)
    return ShootRun(plans, manifests, plan_seconds, unwritten)
