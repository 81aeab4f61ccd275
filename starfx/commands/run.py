"""``starfx run``: a pipeline over the pairs and lone shots of a shoot, or the demo; and what
``compare`` and ``tune`` share with it (the pairs of the user's inputs, the output folder)."""

from __future__ import annotations

import argparse
import atexit
import json
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Iterable
from pathlib import Path

from starfx.commands import options
from starfx.engine.graph.codeversion import module_code_hash
from starfx.engine.graph.overrides import overrides_notice
from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.imaging.imageio import write_image
from starfx.engine.run.planning import final_image_node, plan_pair
from starfx.engine.run.runner import ALL_CORES, RunOptions, run_shoot
from starfx.engine.shoot.pairs import Pair, discover_pairs
from starfx.engine.store.atomic import write_text
from starfx.engine.store.cache import Cache, default_cache_root
from starfx.errors import EXIT_OK, EXIT_PAIR_FAILED, ConfigError, OutputError
from starfx.report.sheet import write_contact_sheet

EXAMPLES = """examples:
  starfx run                               the demo pair, into ./starfx-out
  starfx run SHOOT/ -o out                 every pair in SHOOT, and every lone shot
  starfx run IMG.jpg -o out                one photo: a lone shot, stars sized without depth
  starfx run SHOOT/ -o out --lone skip     the pairs only
  starfx run SHOOT/ -o out -p star-filter --set render.strength=1.5
  starfx run SHOOT/ -o out -n              what a run would compute, and why
  starfx run SHOOT/ -o out --set luminance.color_weights.red=0.5"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("inputs", nargs="*", type=Path, help="folders or images; none: the demo")
    options.add_pipeline_option(parser)
    parser.add_argument("-o", "--out", type=Path, default=Path("starfx-out"), help="output folder")
    options.add_batch_options(parser)
    options.add_lone_option(parser)
    options.add_set_option(parser)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    options.add_overrides_options(parser)
    options.add_dry_run_options(parser)
    parser.add_argument(
        "--backend",
        choices=("loky", "dask"),
        default="loky",
        help="loky: local worker processes; dask: the cluster at --scheduler",
    )
    parser.add_argument(
        "--scheduler",
        default=os.environ.get("STARFX_SCHEDULER"),
        metavar="tcp://HOST:PORT",
        help="dask scheduler (else $STARFX_SCHEDULER); cache and -o must be on shared storage",
    )


def main(args: argparse.Namespace) -> int:
    args.jobs = jobs_to_use(args.jobs)
    pipeline = load_pipeline(args.pipeline, args.overrides)
    final_image_node(pipeline)  # a pipeline with no result to write: refused before any work
    scheduler = _scheduler(args)
    out_dir = output_folder(args.out.resolve(), args.dry_run)
    pairs, skipped, unreadable = input_pairs(
        args.inputs, out_dir, make_demo=not args.dry_run, lone_shots=args.lone_shots
    )
    refuse_overwriting_inputs(pairs, out_dir, args.inputs)
    cache = Cache(default_cache_root(args.cache))
    settings = run_options(args, scheduler, out_dir)
    files = settings.pair_files
    files.result_names(pairs)  # a result name --name cannot make: refused before any work
    if args.dry_run:
        from starfx.report.dryrun import dry_run

        plans = [plan_pair(pair, pipeline, cache, settings.overrides_dir) for pair in pairs]
        # The files, not the format alone: the result's name too is the run's.
        return print_dry_run(dry_run(plans, pipeline, cache, out_dir, files), args.json)
    if args.json:
        raise ConfigError("--json goes with --dry-run")
    if not args.quiet and args.inputs:
        _say_pairing(pairs, skipped)
    shoot = run_shoot(pairs, pipeline, cache, out_dir, settings, skipped)
    manifests = shoot.manifests
    failed = say_outcome(manifests, shoot.unwritten)
    if not args.quiet:
        done = len(manifests) - sum(m["status"] != "ok" for m in manifests)
        lone = sum(pair.lone for pair in pairs)
        kinds = f" ({counted(len(pairs) - lone, 'pair')}, {counted(lone, 'lone shot')})"
        print(
            f"starfx: {done} of {len(manifests)}{kinds if lone else ' pairs'} rendered into"
            f" {out_dir}",
            file=sys.stderr,
        )
    return EXIT_PAIR_FAILED if failed or unreadable else EXIT_OK


def run_options(args: argparse.Namespace, scheduler: str | None, out_dir: Path) -> RunOptions:
    """The RunOptions of ``run`` and ``compare``'s shared flags, into ``out_dir``."""
    return RunOptions(
        args.jobs,
        not args.quiet,
        args.max_megapixels,
        scheduler,
        args.keep_decoded,
        args.format,
        write_contact_sheet if args.sheets else None,
        quality=args.quality,
        result_name=args.result_name,
        overrides_dir=options.overrides_folder(args, out_dir),
    )


def _listed(names: list[str]) -> str:
    """``a``, ``a, b, c`` or ``a, b, c and 4 more``."""
    shown = ", ".join(names[:NAMED_PER_WARNING])
    hidden = len(names) - NAMED_PER_WARNING
    return f"{shown} and {hidden} more" if hidden > 0 else shown


def print_dry_run(document: dict, as_json: bool) -> int:
    from starfx.report.dryrun import format_dry_run

    print(json.dumps(document, indent=1) if as_json else format_dry_run(document), end="")
    return EXIT_OK


NAMED_PER_WARNING = 3  # pairs named beside a warning they share; the rest are counted


def say_outcome(manifests: list[dict], unwritten: list[str], prefix: str = "") -> int:
    """The pairs' warnings, then their failures and each contact sheet not written, on stderr
    (pairs named ``prefix`` + name); how many failed.

    A warning several pairs share is said once, naming the first of them and counting the rest
    (a folder of lone shots says why they are lone once, not once a photo); each manifest
    keeps its own.
    """
    sharing: dict[str, list[str]] = {}
    for manifest in manifests:
        notice = overrides_notice(manifest.get("overrides"))
        if notice:
            print(f"starfx: {prefix}{manifest['pair']}: {notice}", file=sys.stderr)
        for warning in manifest["warnings"]:
            sharing.setdefault(warning, []).append(prefix + manifest["pair"])
    for warning, names in sharing.items():
        print(f"starfx: {_listed(names)}: warning: {warning}", file=sys.stderr)
    failed = [m for m in manifests if m["status"] != "ok"]
    for manifest in failed:
        print(f"starfx: {prefix}{manifest['pair']} failed: {manifest['error']}", file=sys.stderr)
    for error in unwritten:
        print(f"starfx: contact sheet not written: {error}", file=sys.stderr)
    return len(failed) + len(unwritten)


def _scheduler(args: argparse.Namespace) -> str | None:
    """The dask scheduler's address for ``--backend dask``, else None (local loky workers)."""
    if args.backend == "loky":
        return None
    if not args.scheduler:
        raise ConfigError("--backend dask needs --scheduler tcp://HOST:PORT (or $STARFX_SCHEDULER)")
    if not re.fullmatch(r"(tcp|tls|ucx|inproc)://[^\s/:]+(:\d+)?/?", args.scheduler):
        raise ConfigError(f"--scheduler {args.scheduler!r}: not an address like tcp://HOST:PORT")
    return args.scheduler


def _write_demo_pair(folder: Path) -> Pair:
    """The built-in demo: the synthetic night scene, written as a pair of PNG images.

    The pair is made again only when the generator's code changed since it was written.
    """
    from starfx import synthetic

    pair = Pair("demo", folder / "demo_L.png", folder / "demo_R.png")
    stamp = folder / "generator.sha256"
    version = module_code_hash(synthetic.__name__)
    fresh = pair.base.is_file() and pair.match.is_file() and stamp.is_file()
    if not fresh or stamp.read_text() != version:
        scene = synthetic.night_scene()
        write_image(pair.base, scene.base)
        write_image(pair.match, scene.match)
        write_text(stamp, version)
    return pair


def output_folder(folder: Path, dry_run: bool) -> Path:
    """``-o``, made when missing (not by a dry run); a one-line error when it is a file or
    cannot be written, before any work."""
    if folder.is_file():
        raise ConfigError(f"{folder}: -o names a file, not a folder")
    if dry_run:
        return folder
    try:
        folder.mkdir(parents=True, exist_ok=True)
        write_text(folder / ".starfx-write-check", "")
        (folder / ".starfx-write-check").unlink()
    except FileExistsError:
        raise ConfigError(f"{folder}: -o names a file, not a folder") from None
    except (OSError, OutputError) as error:
        reason = getattr(error.__cause__ or error, "strerror", None) or error
        raise ConfigError(f"{folder}: cannot write the outputs there ({reason})") from None
    return folder


def refuse_overwriting_inputs(pairs: list[Pair], out_dir: Path, inputs: Iterable[Path]) -> None:
    """Outputs never land in a folder that holds input images, directly or, below a folder of
    ``inputs``, in a subfolder: nothing there is overwritten, and a later run of the same
    folders neither takes a result for a photo nor passes over the photos below (a folder
    holding a ``run.json`` is no input)."""
    named = [folder.resolve() for folder in map(Path, inputs) if folder.is_dir()]
    searched = any(out_dir.is_relative_to(root) for root in named)  # the next run searches it
    for pair in pairs:
        for image in (pair.base, pair.match):
            # Where the name is and where a link leads: a linked input still lies in its folder.
            for folder in (image.resolve().parent, image.absolute().parent.resolve()):
                if folder == out_dir or (searched and folder.is_relative_to(out_dir)):
                    raise ConfigError(
                        f"{out_dir}: the output folder holds input images"
                        f" ({folder.relative_to(out_dir) / image.name}); choose another -o"
                    )


SKIPS_SAID = 5  # images skipped that a run names on the terminal; run.json lists them all


def input_pairs(
    inputs: list[Path], out_dir: Path, make_demo: bool = True, lone_shots: bool = True
) -> tuple[list[Pair], dict[str, str], int]:
    """The pairs in the folders and images named, with the lone shots (``lone_shots``), or the
    demo pair (written into OUT; without ``make_demo``, a dry run's, into a temporary folder
    when OUT has none yet: the same bytes, so the same keys); the images skipped (path -> why,
    each said); and how many folders could not be read (each said, and the run then exits 1)."""
    if not inputs:
        folder = out_dir / "demo-pair"
        if not make_demo and not (folder / "demo_L.png").is_file():
            folder = Path(tempfile.mkdtemp(prefix="starfx-demo-"))
            atexit.register(shutil.rmtree, folder, True)
        if make_demo or folder != out_dir / "demo-pair":
            return [_write_demo_pair(folder)], {}, 0
        return [Pair("demo", folder / "demo_L.png", folder / "demo_R.png")], {}, 0
    discovery = discover_pairs(inputs, lone_shots)
    for image, reason in list(discovery.unpaired.items())[:SKIPS_SAID]:
        print(f"starfx: skipped {image}: {reason}", file=sys.stderr)
    if len(discovery.unpaired) > SKIPS_SAID:
        print(
            f"starfx: skipped {len(discovery.unpaired) - SKIPS_SAID} more images; `starfx pairs`"
            " says why",
            file=sys.stderr,
        )
    for problem in discovery.unreadable:
        print(f"starfx: skipped {problem}", file=sys.stderr)
    skipped = {str(image): why for image, why in discovery.unpaired.items()}
    return discovery.pairs, skipped, len(discovery.unreadable)


def _say_pairing(pairs: list[Pair], skipped: dict[str, str]) -> None:
    """One line at the start of a run: how the pairs were found, how many images are lone
    shots and how many were skipped."""
    kinds: dict[str, int] = {}
    for pair in pairs:
        if not pair.lone:
            kind = pair.reason.split(":")[0].split(" line ")[0]
            kinds[kind] = kinds.get(kind, 0) + 1
    shown = ", ".join(f"{count} by {kind}" for kind, count in kinds.items())
    lone = sum(pair.lone for pair in pairs)
    print(
        f"starfx: {counted(len(pairs) - lone, 'pair')}{f' ({shown})' if shown else ''},"
        f" {counted(lone, 'lone shot')}, {counted(len(skipped), 'image')} skipped"
        + ("; `starfx pairs` says why" if skipped or lone else ""),
        file=sys.stderr,
    )


def counted(count: int, noun: str) -> str:
    """``3 pairs``, ``1 lone shot``."""
    return f"{count} {noun}{'' if count == 1 else 's'}"


def jobs_to_use(jobs: int | None) -> int:
    """``-j``: the cores to use (None: all)."""
    if jobs is None:
        return ALL_CORES
    if jobs < 1:
        raise ConfigError(f"-j {jobs}: needs at least 1 job")
    return jobs
