"""``starfx compare``: pipeline variants over the same pairs, side by side (A/B)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from starfx.commands import options
from starfx.commands.run import (
    input_pairs,
    jobs_to_use,
    output_folder,
    print_dry_run,
    refuse_overwriting_inputs,
    run_options,
    say_outcome,
)
from starfx.engine.run.planning import plan_pair
from starfx.engine.store.cache import Cache, default_cache_root
from starfx.errors import EXIT_OK, EXIT_PAIR_FAILED, ConfigError

EXAMPLES = """examples:
  starfx compare SHOOT/ -p default -p star-filter -o ab   then open ab/compare.html
  starfx compare -p default -p my.yaml -n                what each variant would compute"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from starfx.report.ranking import RANKS

    parser.add_argument("inputs", nargs="*", type=Path, help="folders or images; none: the demo")
    parser.add_argument(
        "-p",
        "--pipeline",
        dest="pipelines",
        action="append",
        required=True,
        help="YAML path or shipped name; give two or more, or one with --vary",
    )
    parser.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="NODE.PARAM=V1,V2,...",
        help="one variant per value of the param (YAML, as --set's) on the first -p pipeline,"
        " named PARAM=V; repeated, one per combination of the values; any further -p"
        " pipelines follow those as variants of their own",
    )
    parser.add_argument(
        "--rank",
        choices=RANKS,
        default="given",
        help="the order of the variants' tables: as given, by stars (most first), or by psnr"
        " against the first variant (closest first; only then is PSNR shown)",
    )
    parser.add_argument(
        "-o", "--out", type=Path, default=Path("starfx-compare"), help="output folder"
    )
    options.add_batch_options(parser)
    options.add_lone_option(parser)
    options.add_set_option(parser, ", in every pipeline")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    options.add_overrides_options(parser)
    options.add_dry_run_options(parser)


def main(args: argparse.Namespace) -> int:
    args.jobs = jobs_to_use(args.jobs)
    if len(args.pipelines) < 2 and not args.vary:
        raise ConfigError(
            "compare needs two or more pipelines (-p A.yaml -p B.yaml), or one with --vary"
            " NODE.PARAM=V1,V2"
        )
    from starfx.report import compare as comparison

    variants = comparison.load_variants(args.pipelines, args.overrides, args.vary)
    if len(variants) < 2:
        raise ConfigError(f"compare needs two or more variants; --vary gives {len(variants)}")
    out_dir = output_folder(args.out.resolve(), args.dry_run)
    pairs, _, unreadable = input_pairs(
        args.inputs, out_dir, make_demo=not args.dry_run, lone_shots=args.lone_shots
    )
    for folder in (out_dir, *(out_dir / variant.name for variant in variants)):
        refuse_overwriting_inputs(pairs, folder, args.inputs)
    cache = Cache(default_cache_root(args.cache))
    if args.dry_run:
        from starfx.report.dryrun import dry_run_variants

        overrides_dir = options.overrides_folder(args, out_dir)
        planned = [
            (
                v.name,
                v.pipeline,
                [plan_pair(pair, v.pipeline, cache, overrides_dir) for pair in pairs],
            )
            for v in variants
        ]
        files = run_options(args, None, out_dir).pair_files
        files.result_names(pairs)  # a result name --name cannot make: refused before any work
        document = dry_run_variants(planned, cache, out_dir, files)
        return print_dry_run(document, args.json)
    if args.json:
        raise ConfigError("--json goes with --dry-run")
    settings = run_options(args, None, out_dir)
    runs = comparison.run_variants(variants, pairs, cache, out_dir, settings)
    document = comparison.write_comparison(runs, out_dir, args.rank)
    failed = sum(say_outcome(run.manifests, run.unwritten, f"{run.variant.name}/") for run in runs)
    print(comparison.summary_table(document), end="")
    if not args.quiet:
        page = out_dir / "compare.html"
        print(
            f"starfx: {len(variants)} variants over {len(pairs)} pairs compared: {page}",
            file=sys.stderr,
        )
    return EXIT_PAIR_FAILED if failed or unreadable else EXIT_OK
