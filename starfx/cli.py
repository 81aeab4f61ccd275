"""The ``starfx`` command line. Exit: 0 all pairs ok, 1 a pair failed, 2 usage or config error."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from starfx import __version__
from starfx.engine import registry
from starfx.engine.cache import Cache, default_cache_root
from starfx.engine.pairs import Pair, discover_pairs
from starfx.engine.pipeline import load_pipeline
from starfx.engine.resources import shipped_names
from starfx.engine.runner import final_image_path, plan_pair, run_pairs, write_run_summary
from starfx.errors import ConfigError, StarfxError

EXIT_OK, EXIT_PAIR_FAILED, EXIT_USAGE = 0, 1, 2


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
    run.add_argument(
        "--cache", type=Path, help="cache folder (else $STARFX_CACHE, ./.starfx-cache)"
    )
    run.add_argument("-j", "--jobs", type=int, default=os.cpu_count() or 1, help="parallel pairs")
    run.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="NODE.PARAM=VALUE",
        help="override a param (or NODE.impl=NAME); repeatable",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar")

    commands.add_parser("list", help="stages, implementations, shipped pipelines and textures")
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.command == "list":
            return _list()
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
    out_dir = args.out.resolve()
    if args.inputs:
        discovery = discover_pairs(args.inputs)
        pairs = discovery.pairs
        for image in discovery.unpaired:
            print(f"starfx: skipped {image}: pairs with no other image", file=sys.stderr)
    else:
        pairs = [_write_demo_pair(out_dir / "demo-pair")]
    _refuse_overwriting_inputs(pairs, out_dir)
    cache = Cache(default_cache_root(args.cache))
    plans = [plan_pair(pair, pipeline, cache) for pair in pairs]
    manifests = run_pairs(plans, pipeline, cache, out_dir, args.jobs, progress=not args.quiet)
    write_run_summary(out_dir, pipeline, manifests)
    failed = [m for m in manifests if m["status"] != "ok"]
    for manifest in failed:
        print(f"starfx: {manifest['pair']} failed: {manifest['error']}", file=sys.stderr)
    if not args.quiet:
        done = len(manifests) - len(failed)
        print(f"starfx: {done} of {len(manifests)} pairs rendered into {out_dir}", file=sys.stderr)
    return EXIT_PAIR_FAILED if failed else EXIT_OK


def _write_demo_pair(folder: Path) -> Pair:
    """The built-in demo: the synthetic night scene, written as a pair of PNG images."""
    from starfx.engine.imageio import write_image
    from starfx.synthetic import night_scene

    scene = night_scene()
    pair = Pair("demo", folder / "demo_L.png", folder / "demo_R.png")
    write_image(pair.base, scene.base)
    write_image(pair.match, scene.match)
    return pair


def _refuse_overwriting_inputs(pairs: list[Pair], out_dir: Path) -> None:
    inputs = {path.resolve() for pair in pairs for path in (pair.base, pair.match)}
    for pair in pairs:
        for output in (final_image_path(out_dir, pair), out_dir / f"{pair.name}.json"):
            if output in inputs:
                raise ConfigError(f"{output}: output would overwrite an input; choose another -o")


def _list() -> int:
    for stage, names in registry.stages().items():
        print(f"stage {stage}: {', '.join(names)}")
    print(f"pipelines: {', '.join(shipped_names('pipelines'))}")
    print(f"textures: {', '.join(shipped_names('textures'))}")
    return EXIT_OK
