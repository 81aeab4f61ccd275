"""``starfx tune SHOOT/``: the look of each pair tuned by hand on a local page."""

from __future__ import annotations

import argparse
import ipaddress
import sys
from pathlib import Path

from starfx.commands import options
from starfx.commands.run import input_pairs, output_folder, refuse_overwriting_inputs
from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.store.cache import Cache, default_cache_root
from starfx.errors import EXIT_OK, ConfigError
from starfx.tune.server import TuneServer
from starfx.tune.session import TuneSession

EXAMPLES = """examples:
  starfx tune SHOOT/ -o out        then open the URL it prints; Ctrl-C stops it
  starfx tune SHOOT/ -o out -p star-filter --port 8800"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("inputs", nargs="+", type=Path, help="the shoot's folders or images")
    options.add_lone_option(parser)
    options.add_pipeline_option(parser, "the pipeline to start from")
    options.add_set_option(parser, ", to start from")
    parser.add_argument("-o", "--out", type=Path, default=Path("starfx-out"), help="output folder")
    options.add_cache_option(parser)
    options.add_overrides_options(parser, ignorable=False)
    parser.add_argument("--port", type=_port, default=8765, help="port to serve on (0: any free)")
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to serve on; another than loopback lets anyone who has the URL tune",
    )


def main(args: argparse.Namespace) -> int:
    pipeline = load_pipeline(args.pipeline, args.overrides)
    out_dir = output_folder(args.out.resolve(), dry_run=False)
    pairs, _, _ = input_pairs(args.inputs, out_dir, lone_shots=args.lone_shots)
    refuse_overwriting_inputs(pairs, out_dir, args.inputs)
    cache = Cache(default_cache_root(args.cache))
    overrides_dir = options.overrides_folder(args, out_dir)
    session = TuneSession(pairs, pipeline, cache, out_dir, overrides_dir=overrides_dir)
    try:
        server = TuneServer(session, args.host, args.port)
    except OSError as error:
        raise ConfigError(
            f"--host {args.host} --port {args.port}: cannot serve there ({error.strerror});"
            " --port 0 takes any free port"
        ) from None
    if not _loopback(args.host):
        print(
            f"starfx tune: warning: --host {args.host} is reachable from the network: anyone"
            " who can reach this machine and has the URL can tune the shoot and write its"
            " overrides files",
            file=sys.stderr,
        )
    print(
        f"starfx tune: {len(pairs)} pairs, pipeline {pipeline.path.stem}; open {server.url}"
        " (Ctrl-C stops)",
        file=sys.stderr,
        flush=True,
    )
    with server:
        try:
            server.serve_forever()
        except KeyboardInterrupt:
            print("starfx tune: stopped", file=sys.stderr)
    return EXIT_OK


def _port(text: str) -> int:
    """A TCP port, 0 (any free one) to 65535."""
    if not (text.strip().isdigit() and 0 <= int(text) <= 65535):
        raise argparse.ArgumentTypeError(f"{text!r} is not a port: 0 (any free one) to 65535")
    return int(text)


def _loopback(host: str) -> bool:
    """Whether ``host`` is this machine alone (127.0.0.0/8, ::1, localhost), not a network."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:  # a host name: whatever it resolves to may be reachable
        return False
