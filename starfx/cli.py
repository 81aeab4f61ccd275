"""The ``starfx`` command line. Exit: 0 all pairs ok, 1 a pair failed, 2 usage or config error."""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from starfx import __version__
from starfx.api import read_manifest
from starfx.engine import registry
from starfx.engine.artifacts import to_json
from starfx.engine.atomic import write_text
from starfx.engine.cache import Cache, default_cache_root
from starfx.engine.imageio import write_image
from starfx.engine.pairs import Pair, discover_pairs
from starfx.engine.pipeline import choice_name, load_pipeline
from starfx.engine.resources import shipped_names
from starfx.engine.runner import ALL_CORES, plan_pair, run_pairs, write_run_summary
from starfx.errors import ConfigError, StarfxError
from starfx.report import compare, graph, inspection
from starfx.report.sheet import write_contact_sheets

EXIT_OK, EXIT_PAIR_FAILED, EXIT_USAGE = 0, 1, 2
DEFAULT_MAX_MEGAPIXELS = 100.0
# Modules of starfx.evaluation, each with add_arguments(parser) and run(args) -> exit code.
EVALUATIONS = ("depth", "highlights", "real", "bench")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own exit code is already 2
        raise ConfigError(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="starfx", description="Depth-aware star effects for night stereo pairs.")
    parser.add_argument("--version", action="version", version=f"starfx {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = commands.add_parser("run", help="render star effects for stereo pairs (or the demo)")
    run.add_argument("inputs", nargs="*", type=Path, help="folders or images; none: the demo")
    run.add_argument("-p", "--pipeline", default="default", help="YAML path or shipped name")
    run.add_argument("-o", "--out", type=Path, default=Path("starfx-out"), help="output folder")
    _add_batch_options(run)
    run.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="NODE.PARAM=VALUE",
        help="override a param (or NODE.impl=NAME); repeatable",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument(
        "-n",
        "--dry-run",
        action="store_true",
        help="say per pair and node whether it would be computed or cached, and why; run nothing",
    )
    run.add_argument(
        "--json", action="store_true", help="with --dry-run: print the verdicts as JSON"
    )
    run.add_argument(
        "--backend",
        choices=("loky", "dask"),
        default="loky",
        help="loky: local worker processes; dask: the cluster at --scheduler",
    )
    run.add_argument(
        "--scheduler",
        default=os.environ.get("STARFX_SCHEDULER"),
        metavar="tcp://HOST:PORT",
        help="dask scheduler (else $STARFX_SCHEDULER); cache and -o must be on shared storage",
    )

    listing = commands.add_parser(
        "list", help="stages, implementations, shipped pipelines and textures"
    )
    listing.add_argument(
        "target",
        nargs="?",
        metavar="STAGE[/IMPL]",
        help="also each implementation's inputs, params with their defaults, and outputs",
    )
    _add_report_commands(commands)

    cache = commands.add_parser("cache", help="look after the cache of node outputs")
    cache_commands = cache.add_subparsers(dest="cache_command", required=True, parser_class=_Parser)
    for name, help_text in (
        ("ls", "list the entries, least recently used first"),
        ("verify", "check every entry's files against their checksums"),
        ("gc", "remove least recently used entries down to --max-size"),
    ):
        sub = cache_commands.add_parser(name, help=help_text)
        sub.add_argument(
            "--cache", type=Path, help="cache folder (else $STARFX_CACHE, ./.starfx-cache)"
        )
        if name == "verify":
            sub.add_argument("--discard", action="store_true", help="remove damaged entries")
        if name == "gc":
            sub.add_argument("--max-size", required=True, type=_size_bytes, help="e.g. 500M, 20G")

    evaluate = commands.add_parser("eval", help="measure stages against scenes with known truth")
    evaluations = evaluate.add_subparsers(dest="evaluation", required=True, parser_class=_Parser)
    for name in EVALUATIONS:
        module = importlib.import_module(f"starfx.evaluation.{name}")
        module.add_arguments(evaluations.add_parser(name, help=module.__doc__.splitlines()[0]))

    texture = commands.add_parser("texture", help="make star textures")
    texture_commands = texture.add_subparsers(dest="texture_command", required=True)
    make = texture_commands.add_parser(
        "make", help="write a diffraction star (or a star-filter star) as a 16-bit PNG, TIFF or EXR"
    )
    make.add_argument("--blades", type=int, default=6, help="aperture blades (odd N gives 2N rays)")
    make.add_argument("--roundness", type=float, default=0.0, help="blade curvature, 0 to 1")
    make.add_argument("--rotation", type=float, default=0.0, help="degrees, counter-clockwise")
    make.add_argument("--star-filter", type=int, metavar="POINTS", help="4, 6 or 8 point filter")
    make.add_argument("--gamma", type=float, default=0.3, help="tone: alpha = intensity ** gamma")
    make.add_argument(
        "--dispersion", type=float, default=0.0, help="0 to 1: spread of wavelengths (RGB if > 0)"
    )
    make.add_argument("--size", type=int, default=512, help="texture side in pixels")
    make.add_argument("-o", "--out", type=Path, required=True, help="file to write")
    make.add_argument("--preview", type=Path, help="also write an 8-bit PNG preview here")
    return parser


def _add_batch_options(parser: argparse.ArgumentParser) -> None:
    """The cache, core budget and size limit of a command that runs pairs (run, compare)."""
    parser.add_argument(
        "--cache", type=Path, help="cache folder (else $STARFX_CACHE, ./.starfx-cache)"
    )
    parser.add_argument(
        "-j",
        "--jobs",
        type=int,
        default=ALL_CORES,
        help=f"cores to use, one pair on each (default {ALL_CORES}: all; a single pair uses"
        " them all)",
    )
    parser.add_argument(
        "--max-megapixels",
        type=float,
        default=DEFAULT_MAX_MEGAPIXELS,
        help=f"refuse larger images (default {DEFAULT_MAX_MEGAPIXELS:g}: what 2 jobs fit in 24 GB)",
    )


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.command == "list":
            return _list(args.target)
        if args.command == "texture":
            return _make_texture(args)
        if args.command == "cache":
            return _cache(args)
        if args.command == "eval":
            return importlib.import_module(f"starfx.evaluation.{args.evaluation}").run(args)
        if args.command == "compare":
            return _compare(args)
        if args.command == "inspect":
            return _inspect(args)
        if args.command == "graph":
            return _graph(args)
        return _run(args)
    except StarfxError as error:
        print(f"starfx: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("starfx: interrupted", file=sys.stderr)
        return 130


def _run(args: argparse.Namespace) -> int:
    if args.jobs < 1:
        raise ConfigError(f"-j {args.jobs}: needs at least 1 job")
    pipeline = load_pipeline(args.pipeline, args.overrides)
    scheduler = _scheduler(args)
    out_dir = args.out.resolve()
    pairs = _input_pairs(args.inputs, out_dir, make_demo=not args.dry_run)
    _refuse_overwriting_inputs(pairs, out_dir)
    cache = Cache(default_cache_root(args.cache))
    plans = [plan_pair(pair, pipeline, cache) for pair in pairs]
    if args.dry_run:
        from starfx.report.dryrun import dry_run, format_dry_run

        document = dry_run(plans, pipeline, cache, out_dir)
        print(json.dumps(document, indent=1) if args.json else format_dry_run(document), end="")
        return EXIT_OK
    if args.json:
        raise ConfigError("--json goes with --dry-run")
    manifests = run_pairs(
        plans, pipeline, cache, out_dir, args.jobs, not args.quiet, args.max_megapixels, scheduler
    )
    write_run_summary(out_dir, pipeline, manifests)
    write_contact_sheets(manifests, out_dir)
    for manifest in manifests:
        for warning in manifest["warnings"]:
            print(f"starfx: {manifest['pair']}: warning: {warning}", file=sys.stderr)
    failed = [m for m in manifests if m["status"] != "ok"]
    for manifest in failed:
        print(f"starfx: {manifest['pair']} failed: {manifest['error']}", file=sys.stderr)
    if not args.quiet:
        done = len(manifests) - len(failed)
        print(f"starfx: {done} of {len(manifests)} pairs rendered into {out_dir}", file=sys.stderr)
    return EXIT_PAIR_FAILED if failed else EXIT_OK


def _scheduler(args: argparse.Namespace) -> str | None:
    """The dask scheduler's address for ``--backend dask``, else None (local loky workers)."""
    if args.backend == "loky":
        return None
    if not args.scheduler:
        raise ConfigError("--backend dask needs --scheduler tcp://HOST:PORT (or $STARFX_SCHEDULER)")
    return args.scheduler


def _write_demo_pair(folder: Path) -> Pair:
    """The built-in demo: the synthetic night scene, written as a pair of PNG images.

    The pair is made again only when the generator's code changed since it was written.
    """
    from starfx import synthetic

    pair = Pair("demo", folder / "demo_L.png", folder / "demo_R.png")
    stamp = folder / "generator.sha256"
    version = registry.module_code_hash(synthetic.__name__)
    fresh = pair.base.is_file() and pair.match.is_file() and stamp.is_file()
    if not fresh or stamp.read_text() != version:
        scene = synthetic.night_scene()
        write_image(pair.base, scene.base)
        write_image(pair.match, scene.match)
        write_text(stamp, version)
    return pair


def _make_texture(args: argparse.Namespace) -> int:
    import cv2

    from starfx import diffraction

    try:
        if args.star_filter is not None:
            alpha = diffraction.star_filter(
                args.star_filter, args.rotation, args.size, args.gamma, args.dispersion
            )
        else:
            alpha = diffraction.aperture_star(
                args.blades, args.roundness, args.rotation, args.size, args.gamma, args.dispersion
            )
    except ValueError as error:
        raise ConfigError(str(error)) from error
    if args.out.suffix.lower() in (".exr", ".hdr"):
        pixels = alpha
    else:
        pixels = np.round(alpha * 65535.0).astype(np.uint16)
    write_image(args.out, pixels)
    print(f"starfx: wrote {args.out}", file=sys.stderr)
    if args.preview is not None:
        side = min(args.size, 256)  # a thumbnail: textures/previews/ is for looking at
        small = cv2.resize(alpha, (side, side), interpolation=cv2.INTER_AREA)
        write_image(args.preview, np.round(np.clip(small, 0, 1) * 255.0).astype(np.uint8))
        print(f"starfx: wrote {args.preview}", file=sys.stderr)
    return EXIT_OK


def _refuse_overwriting_inputs(pairs: list[Pair], out_dir: Path) -> None:
    """Outputs never land in a folder that holds input images: nothing there is overwritten."""
    for pair in pairs:
        for image in (pair.base, pair.match):
            if image.resolve().parent == out_dir:
                raise ConfigError(
                    f"{out_dir}: the output folder holds input images; choose another -o"
                )


def _size_bytes(text: str) -> int:
    """``500M``, ``20G``, ``1.5GB``, ``123`` (bytes) as a number of bytes."""
    units = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}
    number = text.strip().upper().removesuffix("B").removesuffix("I")
    unit = number[-1:] if number[-1:] in units else ""
    try:
        return int(float(number[: len(number) - len(unit)]) * units[unit])
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a size like 500M or 20G") from None


def _human(size_bytes: float) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if size_bytes < 1024 or unit == "GB":
            return f"{size_bytes:.0f} {unit}" if unit == "B" else f"{size_bytes:.1f} {unit}"
        size_bytes /= 1024
    return ""


def _cache(args: argparse.Namespace) -> int:
    cache = Cache(default_cache_root(args.cache))
    if args.cache_command == "ls":
        entries = sorted(cache.entries(), key=lambda entry: entry.directory.stat().st_mtime)
        for entry in entries:
            used = time.strftime("%Y-%m-%d %H:%M", time.localtime(entry.directory.stat().st_mtime))
            node = f"{entry.record.get('node', '?')} ({entry.record.get('impl', '?')})"
            print(f"{entry.key[:16]}  {used}  {_human(entry.size_bytes):>9}  {node}")
        total = sum(entry.size_bytes for entry in entries)
        print(f"{len(entries)} entries, {_human(total)} in {cache.root}")
        return EXIT_OK
    if args.cache_command == "verify":
        damaged = 0
        for entry in cache.entries():
            for problem in entry.problems():
                damaged += 1
                print(f"{entry.key[:16]} {entry.record.get('node', '?')}: {problem}")
                if args.discard:
                    cache.discard(entry.key)
        for directory in cache.broken_entries():
            damaged += 1
            print(f"{directory.name[:16]}: no readable entry.json")
            if args.discard:
                cache.discard(directory.name)
        action = "discarded" if args.discard else "will be recomputed when next needed"
        print(f"starfx: {damaged} damaged" + (f", {action}" if damaged else ""), file=sys.stderr)
        return EXIT_PAIR_FAILED if damaged and not args.discard else EXIT_OK
    removed = cache.collect_garbage(args.max_size)
    freed = sum(entry.size_bytes for entry in removed)
    print(f"starfx: removed {len(removed)} entries, {_human(freed)}", file=sys.stderr)
    return EXIT_OK


def _list(target: str | None) -> int:
    if target is not None:
        stage, _, name = target.partition("/")
        # An unknown stage has no names; looking up "" in it is the error that lists the known.
        names = [name] if name else registry.stages().get(stage, [""])
        for implementation in [registry.lookup(stage, name) for name in names]:
            _describe(implementation)
        return EXIT_OK
    for stage, names in registry.stages().items():
        print(f"stage {stage}: {', '.join(names)}")
    print(f"pipelines: {', '.join(shipped_names('pipelines'))}")
    print(f"textures: {', '.join(shipped_names('textures'))}")
    return EXIT_OK


def _describe(implementation: registry.Implementation) -> None:
    """An implementation as a pipeline names it: its inputs, params (YAML values, as in a
    pipeline file) and outputs."""
    summary = (inspect.getdoc(implementation.function) or "").split("\n\n")[0]
    print(f"{implementation.ident}: {' '.join(summary.split())}")
    print(f"  inputs: {', '.join(implementation.inputs) or '-'}")
    print("  params:" if implementation.defaults else "  params: -")
    for param, default in implementation.defaults.items():
        value = yaml.safe_dump(to_json(default), default_flow_style=True).strip()
        value = value.removesuffix("\n...").strip()
        notes = []
        if param in implementation.choices:
            choices = implementation.choices[param]
            notes.append(f"one of {', '.join(map(choice_name, choices))}")
        if param in implementation.files:
            notes.append(f"a file, or a shipped {implementation.files[param][:-1]}")
        print(f"    {param}: {value}" + (f"  # {'; '.join(notes)}" if notes else ""))
    outputs = (f"{name} ({kind})" for name, kind in implementation.outputs.items())
    print(f"  outputs: {', '.join(outputs)}")


def _input_pairs(inputs: list[Path], out_dir: Path, make_demo: bool = True) -> list[Pair]:
    """The pairs in the folders and images named, or the demo pair (written into OUT)."""
    if not inputs and not make_demo:
        demo = Pair(
            "demo", out_dir / "demo-pair" / "demo_L.png", out_dir / "demo-pair" / "demo_R.png"
        )
        if not (demo.base.is_file() and demo.match.is_file()):
            raise ConfigError(f"{demo.base.parent}: no demo pair yet; a run without -n makes it")
        return [demo]
    if not inputs:
        return [_write_demo_pair(out_dir / "demo-pair")]
    discovery = discover_pairs(inputs)
    for image in discovery.unpaired:
        print(f"starfx: skipped {image}: pairs with no other image", file=sys.stderr)
    return discovery.pairs


def _add_report_commands(commands: argparse._SubParsersAction) -> None:
    """``compare``, ``inspect`` and ``graph``."""
    overrides = {
        "dest": "overrides",
        "action": "append",
        "default": [],
        "metavar": "NODE.PARAM=VALUE",
        "help": "override a param (or NODE.impl=NAME) in every pipeline; repeatable",
    }
    comparing = commands.add_parser(
        "compare", help="run pipeline variants over the same pairs and compare them (A/B)"
    )
    comparing.add_argument("inputs", nargs="*", type=Path, help="folders or images; none: the demo")
    comparing.add_argument(
        "-p",
        "--pipeline",
        dest="pipelines",
        action="append",
        required=True,
        help="YAML path or shipped name; give two or more",
    )
    comparing.add_argument(
        "-o", "--out", type=Path, default=Path("starfx-compare"), help="output folder"
    )
    _add_batch_options(comparing)
    comparing.add_argument("--set", **overrides)
    comparing.add_argument("--quiet", action="store_true", help="no progress bars")

    inspecting = commands.add_parser(
        "inspect", help="a run's nodes: keys, cache hits, params, artifacts; --explain: why"
    )
    inspecting.add_argument("manifest", type=Path, help="OUT/NAME.json")
    inspecting.add_argument("node", nargs="?", help="show this node in full")
    inspecting.add_argument(
        "--explain",
        action="store_true",
        help="why each recomputed node was recomputed, since the previous run into OUT",
    )

    graphing = commands.add_parser("graph", help="a pipeline's graph, as text or Graphviz dot")
    graphing.add_argument("-p", "--pipeline", default="default", help="YAML path or shipped name")
    graphing.add_argument("--set", **overrides)
    graphing.add_argument("--dot", action="store_true", help="Graphviz dot (| dot -Tsvg)")


def _compare(args: argparse.Namespace) -> int:
    if args.jobs < 1:
        raise ConfigError(f"-j {args.jobs}: needs at least 1 job")
    if len(args.pipelines) < 2:
        raise ConfigError("compare needs two or more pipelines (-p A.yaml -p B.yaml)")
    variants = compare.load_variants(args.pipelines, args.overrides)
    out_dir = args.out.resolve()
    pairs = _input_pairs(args.inputs, out_dir)
    for folder in (out_dir, *(out_dir / variant.name for variant in variants)):
        _refuse_overwriting_inputs(pairs, folder)
    cache = Cache(default_cache_root(args.cache))
    runs = compare.run_variants(
        variants, pairs, cache, out_dir, args.jobs, not args.quiet, args.max_megapixels
    )
    compare.write_comparison(runs, cache, out_dir)
    failed = 0
    for run in runs:
        for manifest in run.manifests:
            where = f"{run.variant.name}/{manifest['pair']}"
            for warning in manifest["warnings"]:
                print(f"starfx: {where}: warning: {warning}", file=sys.stderr)
            if manifest["status"] != "ok":
                failed += 1
                print(f"starfx: {where} failed: {manifest['error']}", file=sys.stderr)
    if not args.quiet:
        page = out_dir / "compare.html"
        print(
            f"starfx: {len(variants)} variants over {len(pairs)} pairs compared: {page}",
            file=sys.stderr,
        )
    return EXIT_PAIR_FAILED if failed else EXIT_OK


def _inspect(args: argparse.Namespace) -> int:
    manifest = read_manifest(args.manifest)
    if args.explain:
        print(inspection.explain(manifest), end="")
    elif args.node:
        print(inspection.node_detail(manifest, args.node), end="")
    else:
        print(inspection.node_table(manifest), end="")
    return EXIT_OK


def _graph(args: argparse.Namespace) -> int:
    pipeline = load_pipeline(args.pipeline, args.overrides)
    print(graph.graph_dot(pipeline) if args.dot else graph.graph_text(pipeline), end="")
    return EXIT_OK
